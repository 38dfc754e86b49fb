"""The robot's model: kinematics, limits and the URDF built from them."""
