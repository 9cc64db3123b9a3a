"""Dynamixel Protocol 2.0 for the ErgoJr XL-320 chain: codec, pyserial bus and a chain emulator for tests."""
