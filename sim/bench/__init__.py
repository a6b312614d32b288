"""``lasersam bench`` targets of the simulator.

The perception and planner targets live with their packages (:mod:`lasersam.bench`,
:mod:`planner.bench`).
"""
