"""The dumbdrone fleet simulator: pybullet physics, simulated sensors, battery and firmware."""
