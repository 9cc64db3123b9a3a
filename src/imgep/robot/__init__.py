"""The robot half: the ErgoJr's kinematics and motors, the simulated arena, the camera and ball tracker, and the
robot log format that simulated and real runs both write."""
