import pytest

from sim.loop.timing import StageTimer


class _Clock:
    """A clock that returns the given times in order."""

    def __init__(self, *times: float) -> None:
        self.times = list(times)

    def __call__(self) -> float:
        return self.times.pop(0)


def test_stage_timer_times_nested_stages_and_reports_them():
    seen = []
    timer = StageTimer(lambda name, ms: seen.append((name, ms)), clock=_Clock(0.0, 1.0, 1.25, 2.0))
    with timer("step"):
        with timer("lidar"):
            pass
    assert timer.ms == pytest.approx({"lidar": 250.0, "step": 2000.0})
    assert list(timer.ms) == ["lidar", "step"]  # in the order the stages ended
    assert seen == [("lidar", pytest.approx(250.0)), ("step", pytest.approx(2000.0))]


def test_stage_timer_new_step_and_exceptions():
    timer = StageTimer(clock=_Clock(0.0, 0.5, 10.0, 10.001))
    with timer("physics"):
        pass
    first = timer.ms
    timer.new_step()
    assert timer.ms == {} and first == pytest.approx({"physics": 500.0})  # handed out: kept
    with pytest.raises(RuntimeError), timer("planner"):
        raise RuntimeError("boom")
    assert timer.ms == pytest.approx({"planner": 1.0})  # a failing stage is still timed
