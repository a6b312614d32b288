"""Fixtures of the closed-loop tests: a small scenario and one teach cache for all of them."""

import pytest

from sim.config import Scenario, parse_scenario


def small_scenario_dict() -> dict:
    """A 10 m straight in a small walled lot, a cone on the path, a 32 x 512 LiDAR."""
    return {
        "name": "small",
        "seed": 5,
        "world": {"extent_m": [40.0, 24.0],
                  "buildings": [{"center": [0.0, 7.0], "size_m": [24.0, 4.0, 4.0]},
                                {"center": [2.0, -7.5], "size_m": [16.0, 4.0, 5.0]}],
                  "walls": [{"start": [13.0, -5.0], "end": [13.0, 5.0]}]},
        "route": {"waypoints": [[-6.0, 0.0], [4.0, 0.0]]},
        "lidar": {"beams": 32, "columns": 512},
        "changes": [{"type": "cone", "along": [6.5, 0.2]}],
        "repeat": {"timeout_s": 40.0, "perception_hz": 3.0},
        "planner": {"yaw_rate_ratio": 0.25, "adapt_slip": False, "max_omega_radps": 3.4},
        "vehicle": {"wheel_torque_limit_nm": 120.0},  # the 0.25 ratio's torque
    }


@pytest.fixture(scope="session")
def small_scenario() -> Scenario:
    return parse_scenario(small_scenario_dict(), "<small>")


@pytest.fixture(scope="session")
def teach_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


class Terminated(KeyboardInterrupt):
    """What a SIGTERM handler raises: a KeyboardInterrupt carrying its end reason."""

    end_reason = "terminated"


class Recorder:
    """An EpisodeObserver that records the calls; raises ``Terminated`` at step ``stop_at``."""

    def __init__(self, stop_at: int | None = None) -> None:
        self.calls: list[str] = []
        self.times: list[float] = []
        self.ended: dict | None = None
        self.stop_at = stop_at

    def on_reset(self, session) -> None:
        self.calls.append("reset")
        self.times.append(session.time)

    def on_step(self, session, info) -> None:
        self.calls.append("step")
        self.times.append(info.time)
        if self.stop_at is not None and len(self.times) - 1 == self.stop_at:
            raise Terminated

    def on_end(self, session, metrics) -> None:
        self.calls.append("end")
        self.ended = metrics
