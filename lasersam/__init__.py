"""LaserSAM: LiDAR change detection through virtual camera views (no mujoco, no ompl)."""
