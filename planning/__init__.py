"""Image grasp -> gripper pose -> arm motion: back-projection, selection, differential IK."""
