"""JUnit XML of a check: one testsuite per scenario, one testcase per criterion.

The format CI servers read (GitHub Actions' test reporters, GitLab's ``artifacts:reports:
junit``, Jenkins): a failed criterion is a ``<failure>`` whose message is the outcome's (value,
bound, where the worst sample is), a scenario that could not run an ``<error>`` on each of its
criteria; the measured value and the bound are also the testcase's properties.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from flexobs.check.session import ScenarioResult
from flexobs.outputs import write_atomic

__all__ = ["junit_xml", "write_junit"]


def _num(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else str(x)


def junit_xml(results: Sequence[ScenarioResult]) -> bytes:
    """The JUnit XML document of ``results``."""
    root = ET.Element("testsuites", name="flexobs check")
    totals = {"tests": 0, "failures": 0, "errors": 0}
    for r in results:
        s = r.scenario
        suite = ET.SubElement(root, "testsuite", name=f"{s.file.name}::{s.name}")
        counts = {"tests": 0, "failures": 0, "errors": 0}
        outcomes = {c.name: o for c, o in r.outcomes}
        for c in s.criteria:
            case = ET.SubElement(
                suite,
                "testcase",
                classname=f"{s.file.stem.removesuffix('.cosim')}.{s.name}",
                name=c.name,
                file=str(s.file),
                line=c.where.rsplit(":", 1)[1],
                time=f"{r.seconds / max(1, len(s.criteria)):.3f}",
            )
            counts["tests"] += 1
            o = outcomes.get(c.name)
            if o is None:
                counts["errors"] += 1
                ET.SubElement(case, "error", message=r.error or "not evaluated").text = r.error
                continue
            props = ET.SubElement(case, "properties")
            for key, value in (("value", o.value), ("bound", o.bound)):
                ET.SubElement(props, "property", name=key, value=_num(value))
            if o.worst_time is not None:
                ET.SubElement(props, "property", name="worst_time", value=_num(o.worst_time))
            if o.passed:
                ET.SubElement(case, "system-out").text = o.message
            else:
                counts["failures"] += 1
                ET.SubElement(case, "failure", message=o.message, type=c.kind).text = o.message
        for key, n in counts.items():
            suite.set(key, str(n))
            totals[key] += n
        suite.set("time", f"{r.seconds:.3f}")
    for key, n in totals.items():
        root.set(key, str(n))
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def write_junit(path: str | Path, results: Sequence[ScenarioResult]) -> Path:
    return write_atomic(Path(path), junit_xml(results), "the JUnit XML")
