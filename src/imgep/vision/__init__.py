"""What the robot sees: the webcam's geometry and the VAE's 64×64 observation, the authors' ball tracker, and the
perception both arenas (simulated and real) run every frame through."""
