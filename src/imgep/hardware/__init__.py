"""The robot's hardware: Dynamixel Protocol 2.0 (codec, pyserial bus, chain emulator), the ErgoJr driver, real
cameras over OpenCV and the run-start calibration. It imports no simulator."""
