"""The simulator: the car on its terrain between a track's walls, on a virtual clock, and the
IMU, LiDAR, pose and wheel readings it would give. Pure numpy, no I/O but reading track files."""
