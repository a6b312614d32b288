"""What the robot may know and compute on board; nothing here reads ground truth.

- :mod:`~sim.robot.pose`: planar pose helpers.
- :mod:`~sim.robot.preprocess`: deskew, the clutter filter, the camera-frustum selection.
- :mod:`~sim.robot.registration`: GICP of a scan against the nearest teach submap.
- :mod:`~sim.robot.localization`: the localization modes behind one interface, the odometry.
- :mod:`~sim.robot.perception`: LaserSAM against the teach map, the obstacle gate, latency.
- :mod:`~sim.robot.planning`: obstacle memory, corridor planner, tracker hand-off.
"""
