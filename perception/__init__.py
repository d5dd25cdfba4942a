"""Multi-object, multi-grasp detection (Chu, Xu, Vela 2018): pure torch / numpy / OpenCV.

Nothing here imports Drake or the other packages, so it runs on real images without a simulator.
"""

from pathlib import Path

# The project's models folder (the robot and scene SDF, camera profiles, the shipped weights in
# models/detector/): its one definition, here at the lowest layer that needs it.
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
