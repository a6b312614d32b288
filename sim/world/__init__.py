"""The simulated world: scenario -> MJCF, the vehicle, kinematic pedestrians, physics stepping."""
