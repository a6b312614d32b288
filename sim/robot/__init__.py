"""What the robot may know and compute on board: localization, scan preprocessing.

Nothing here reads ground truth.
"""
