"""Corridor-constrained sampling planner, obstacle memory and path tracker (no mujoco)."""
