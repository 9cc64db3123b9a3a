"""The Poppy ErgoJr's six XL-320 joints as the hardware has them (robot spec §1.1): names, bus ids, how each motor is
mounted, and the angle limits of its firmware. The driver enforces them; the kinematics and the simulated motors
read them here."""

JOINT_NAMES = ("m1", "m2", "m3", "m4", "m5", "m6")
MOTOR_IDS = (1, 2, 3, 4, 5, 6)
ANGLE_LIMITS_DEG = ((-150.0, 150.0), (-90.0, 125.0), (-90.0, 90.0), (-90.0, 90.0), (-90.0, 90.0), (-90.0, 90.0))
ORIENTATIONS = (1, -1, -1, 1, -1, -1)  # +1 direct, −1 indirect (raw motor angle = orientation · q)
