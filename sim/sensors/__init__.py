"""Sensors: the OS1-128-like spinning LiDAR, ray casting, weather clutter."""
