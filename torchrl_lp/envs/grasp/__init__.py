"""The PyBullet Kinova Jaco2 grasping env."""
