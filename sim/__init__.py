"""Simulator: MuJoCo world, vehicle, LiDAR, teach/repeat episodes, gymnasium env, CLI."""
