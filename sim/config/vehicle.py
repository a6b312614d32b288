"""The vehicle section: chassis, wheels, LiDAR mount."""

from __future__ import annotations

from sim.config.types import (
    Section,
    _f,
)


# --------------------------------------------------------------------------- vehicle
class VehicleConfig(Section):
    """Warthog-like skid-steer vehicle. The wheels (0.28 m wide) sit at +-track/2."""

    length_m: float = _f(1.52, "[m], 0.3-10", ge=0.3, le=10)
    width_m: float = _f(1.38, "[m], 0.4-10; at least track_width_m + 0.28 m wheel", ge=0.4, le=10)
    height_m: float = _f(0.83, "[m], 0.5-5 (the chassis starts 0.25 m above ground)", ge=0.5, le=5)
    mass_kg: float = _f(280.0, "[kg], 50-20000 (the four wheels weigh 40 kg)", ge=50, le=20_000)
    wheel_radius_m: float = _f(0.3, "[m], 0.05-2", ge=0.05, le=2)
    track_width_m: float = _f(1.1, "wheel centre to centre [m], (0, 10]; more than the 0.28 m "
                                   "wheel + 0.05 m", gt=0, le=10)
    wheelbase_m: float = _f(1.0, "[m], 0.1-10; at least 2 wheel radii", ge=0.1, le=10)
    wheel_torque_limit_nm: float = _f(
        250.0, "[N m], (0, 10000]; the default (250) is what the [planner] yaw_rate_ratio and "
               "max_omega_radps defaults were measured with", gt=0, le=10_000)
    lidar_mount_z_m: float = _f(0.843, "[m], (0, 10]; above the chassis top", gt=0, le=10)
    struts: bool = _f(True, "LiDAR mast struts that block part of the view, as on the robot")
