"""A sweep's episodes as a JUnit XML report (``lasersam sweep --junit-xml FILE``) for CI dashboards.

One ``<testcase>`` per episode, in job order: ``classname`` the scenario (with its ``--vary``
point), ``name`` ``seed<n>`` (the pytest plugin's item name), ``time`` the episode's wall time
[s]. A case passes when the scenario's own ``[criteria]`` held; otherwise it has a
``<failure type="criteria">``: its message is the verdict's first line and its reasons, its
text the verdict as ``lasersam run`` prints it (:func:`sim.loop.criteria.verdict_text`) and
the end reason. An episode that raised has an ``<error type="episode error">`` with its
one-line error, one whose detector failed (:mod:`lasersam.detectors.contract`) an
``<error type="detector_error">`` with the detector's one line; one without a result yet is
``<skipped>``. Each case's ``<properties>``: ``end_reason``, ``success``, ``scenario_path``.

:class:`JUnitReport` is rewritten atomically (:func:`sim.io.results.atomic_file`) after each
episode and at the end, so the file always parses and a stopped sweep's file lists what
finished.
"""

from __future__ import annotations

import datetime as dt
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim.experiments.sweep.jobs import EpisodeJob, criteria_verdict, episode_scenario
from sim.io.results import atomic_file
from sim.loop.criteria import verdict_text

SUITE_NAME = "lasersam sweep"


class JUnitReport:
    """The report of a sweep's ``jobs``; :meth:`add` each outcome, :meth:`write` the file."""

    def __init__(self, path: str | Path, jobs: Sequence[EpisodeJob]) -> None:
        self.path = Path(path)
        self.jobs = sorted(jobs)
        self.started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
        self.results: dict[EpisodeJob, dict[str, Any]] = {}
        self.errors: dict[EpisodeJob, str] = {}

    def add(self, job: EpisodeJob, result: dict[str, Any] | None, error: str | None) -> None:
        """Record one episode: its result record, or its one-line error."""
        if result is not None:
            self.results[job] = result
            self.errors.pop(job, None)
        else:
            self.errors[job] = error or "unknown error"

    def tree(self) -> ET.Element:
        """The ``<testsuites>`` element of the episodes recorded so far."""
        cases = [self._case(job) for job in self.jobs]
        counts = {k: sum(c.find(k) is not None for c in cases)
                  for k in ("failure", "error", "skipped")}
        total = sum(float(r.get("wall_s") or 0.0) for r in self.results.values())
        attrs = {"name": SUITE_NAME, "tests": str(len(cases)),
                 "failures": str(counts["failure"]), "errors": str(counts["error"]),
                 "skipped": str(counts["skipped"]), "time": f"{total:.3f}"}
        root = ET.Element("testsuites", {k: v for k, v in attrs.items() if k != "skipped"})
        suite = ET.SubElement(root, "testsuite", {**attrs, "timestamp": self.started})
        suite.extend(cases)
        return root

    def write(self) -> Path:
        """Write the file atomically (a reader sees the old or the new one, whole)."""
        root = self.tree()
        ET.indent(root)
        with atomic_file(self.path, "wb") as f:
            ET.ElementTree(root).write(f, encoding="utf-8", xml_declaration=True)
        return self.path

    def _case(self, job: EpisodeJob) -> ET.Element:
        result = self.results.get(job)
        case = ET.Element("testcase", {
            "classname": job.scenario_name, "name": f"seed{job.seed}",
            "time": f"{float((result or {}).get('wall_s') or 0.0):.3f}"})
        if result is None:
            if job in self.errors:
                ET.SubElement(case, "error", {"type": "episode error",
                                              "message": self.errors[job]}).text = self.errors[job]
            else:
                ET.SubElement(case, "skipped", {"message": "not run: the sweep has not "
                                                           "finished this episode"})
            return case
        if result.get("failed"):  # the detector failed (recorded, run again by a rerun)
            failed = result["failed"]
            ET.SubElement(case, "error", {"type": str(failed.get("kind", "detector_error")),
                                          "message": str(failed.get("reason"))}).text = str(
                failed.get("reason"))
            return case
        metrics = result["metrics"]
        props = ET.SubElement(case, "properties")
        for name, value in (("end_reason", metrics.get("end_reason")),
                            ("success", metrics.get("success")),
                            ("scenario_path", job.scenario_path)):
            ET.SubElement(props, "property", {"name": name, "value": str(value)})
        verdict = result.get("criteria") or criteria_verdict(metrics, episode_scenario(job))
        if not verdict["passed"]:
            text = verdict_text(verdict["failures"], job.scenario_name)
            message = f"{text.splitlines()[0]}: {'; '.join(verdict['failures'])}"
            ET.SubElement(case, "failure", {"type": "criteria", "message": message}).text = (
                f"{text}\nend reason: {metrics.get('end_reason')}")
        return case
