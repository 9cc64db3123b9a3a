"""The robot experiment's environments (paper section 3.2): the simulated ErgoJr arena (``sim``) and the real one
(``real``), sharing ``RobotArena`` (``arena``); the simulator's physics, motors, kinematics and camera beside them."""
