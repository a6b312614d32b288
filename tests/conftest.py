"""Shared fixtures: a tiny scenario (short route, coarse LiDAR) that builds and drives fast."""

from __future__ import annotations

import pytest
from scenario_factories import tiny_scenario_dict

from sim.config import Scenario, parse_scenario


@pytest.fixture(autouse=True)
def _int8_lever_pinned_off(request, monkeypatch):
    """MobileSAM's INT8 default pinned off, unless a test is marked ``cpu_levers``.

    On a CPU with VNNI the default turns INT8 on, and its first encode per input shape runs an
    NNCF calibration of minutes: too slow for a suite that builds the default segmenter in
    several files. The choice itself is tested with faked flags both ways
    (tests/lasersam/test_mobile_sam_cpu.py, test_mobile_sam.py) and the INT8 path on a small
    model (test_mobile_sam_int8.py), so the suite passes whichever way the CPU decides.
    """
    if request.node.get_closest_marker("cpu_levers") is None:
        try:
            from lasersam.segmenters.mobile_sam import cpu
        except ImportError:  # pragma: no cover - the package always imports
            return
        monkeypatch.setattr(cpu, "has_int8", lambda: False)


@pytest.fixture
def tiny_scenario() -> Scenario:
    """The tiny scenario, validated."""
    return parse_scenario(tiny_scenario_dict(), "<tiny>")
