"""Multi-object, multi-grasp detection (Chu, Xu, Vela 2018): pure torch / numpy / OpenCV.

Nothing here imports Drake or the other packages, so it runs on real images without a simulator.
"""
