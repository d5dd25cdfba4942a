"""Image grasp -> gripper pose -> differential-IK motion. May use perception's grasp type."""
