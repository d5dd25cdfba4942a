"""The grasp detector network (Chu et al. 2018) built from torchvision's detection parts."""

from perception.model.network import GraspRCNN, build_model

__all__ = ["GraspRCNN", "build_model"]
