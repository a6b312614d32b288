"""Quiet warnings: each kind once, with its count (:mod:`sim.logs`)."""

from __future__ import annotations

import io
import logging
import warnings

from sim.logs import WarningTally, collect_warnings, warnings_once

log = logging.getLogger("sim.test_logs")


def test_same_template_is_one_kind_printed_once_with_its_count() -> None:
    out = io.StringIO()
    with warnings_once(out):
        for seed in range(7):  # 7 episodes, one warning each: 7 of one kind
            log.warning("%s seed %d: the scan leaves %d direction(s) unconstrained", "tiny",
                        seed, 1)
        log.warning("another kind")
        log.info("not a warning")
        assert out.getvalue() == ""  # nothing before the end
    assert out.getvalue().splitlines() == [
        "warning: tiny seed 0: the scan leaves 1 direction(s) unconstrained (repeated 7 times)",
        "warning: another kind",
    ]


def test_messages_without_arguments_are_kinds_by_their_text() -> None:
    with collect_warnings() as tally:
        log.warning("a")
        log.warning("b")
        log.warning("a")
        log.error("a")  # another level: another kind
    assert tally.records() == [{"message": "warning: a", "count": 2},
                               {"message": "warning: b", "count": 1},
                               {"message": "error: a", "count": 1}]
    assert tally.total == 4


def test_warnings_warn_is_captured_and_its_filters_still_hold() -> None:
    out = io.StringIO()
    with warnings_once(out), warnings.catch_warnings():
        warnings.simplefilter("always")
        for _ in range(3):
            warnings.warn("slow path taken", UserWarning, stacklevel=1)
    (line,) = out.getvalue().splitlines()
    assert "UserWarning: slow path taken" in line and line.endswith("(repeated 3 times)")


def test_the_innermost_collector_takes_the_warning() -> None:
    out = io.StringIO()
    with warnings_once(out):
        with collect_warnings() as inner:
            log.warning("episode %d", 1)
            log.warning("episode %d", 2)
        log.warning("outer")
    assert inner.records() == [{"message": "warning: episode 1", "count": 2}]
    assert out.getvalue().splitlines() == ["warning: outer"]


def test_the_lines_come_out_when_the_command_raises() -> None:
    out = io.StringIO()
    try:
        with warnings_once(out):
            log.warning("before the failure")
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert out.getvalue() == "warning: before the failure\n"
    assert not any(isinstance(h, WarningTally) for h in logging.getLogger().handlers)
