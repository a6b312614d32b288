"""The ``[declutter]`` section: the robot's weather pre-filter and its fail-safe threshold."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sim.config.types import Section, _f


class DeclutterConfig(Section):
    """Weather de-noising before change detection (:mod:`sim.robot.declutter`) and fail-safe.

    ``method``: ``dror`` (dynamic radius outlier removal, Charron et al. 2018), ``lior``
    (low-intensity outlier removal, Park et al. 2020), ``dlior`` (both: weak and sparse),
    ``isolated`` (no range-consistent image neighbour) or ``none``. The default, ``dlior`` with
    ``intensity_max`` 60 counts (above a snow flake's 50, below most surfaces' returns), was
    chosen by measurement (README, "Weather"): DROR's recall, none of a cone's returns removed
    (DROR drops a few of its edge returns), half DROR's time. ``grazing_line`` keeps DLIOR
    off steep ground seen at a grazing angle: such returns are weak and their neighbours jump
    in range, but each lies between its neighbours, where a flake lies in front of them.

    ``swamped_fraction``: when the filter removes more than this fraction of the scan's
    returns nearer than ``max_range_m`` for ``swamped_frames`` perception frames in a row,
    perception is swamped: the robot stops (end reason ``perception_swamped`` if it never
    recovers). The default 0.15 is measured: rain or snow at 3000 returns per scan removes
    6-10% of the near returns (the robot drives at full speed), rain at 12000 21% (clutter then
    leaks into the changes and blocks the plan: the robot stops on its own account first).
    """

    method: Literal["none", "isolated", "dror", "lior", "dlior"] = _f(
        "dlior", "pre-filter: dlior, dror, lior, isolated or none")
    max_range_m: float = _f(10.0, "returns farther than this are never removed [m], (0, 100]",
                            gt=0, le=100)
    k_min: Annotated[int, Field(ge=1, le=50)] = _f(3, "neighbours a return needs to stay, 1-50")
    beta: float = _f(3.0, "DROR radius multiplier (radius = max(r_min_m, beta * range * "
                          "horizontal resolution)), 0-20", ge=0, le=20)
    r_min_m: float = _f(0.04, "DROR minimum radius, LIOR's fixed radius [m], (0, 1]",
                        gt=0, le=1)
    intensity_max: float = _f(60.0, "LIOR/DLIOR: returns weaker than this are candidates "
                                    "[counts], 0-1e6", ge=0, le=1e6)
    grazing_line: float = _f(0.25, "dlior: a weak, sparse return on the segment between its "
                                   "two ring or two column neighbours (within this fraction "
                                   "of its length plus r_min_m of its midpoint) is a grazing "
                                   "surface and stays; negative turns the test off, -1 to 1",
                             ge=-1, le=1)
    swamped_fraction: float = _f(0.15, "fail-safe: fraction of near returns removed as "
                                       "clutter above which perception is swamped (the robot "
                                       "slows from 2/3 of it), (0, 1]", gt=0, le=1)
    swamped_frames: Annotated[int, Field(ge=1, le=1000)] = _f(
        3, "fail-safe: consecutive swamped perception frames before the robot stops, 1-1000")
