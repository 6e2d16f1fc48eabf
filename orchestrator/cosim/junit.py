"""JUnit XML reports, the test-result format CI systems read.

The document follows the common schema of Apache Ant's JUnit task (as published in
windyroad/JUnit-Schema, ``JUnit.xsd``): a ``testsuites`` root; each ``testsuite`` carries
``package``, ``id``, ``name``, ``timestamp`` (``YYYY-MM-DDTHH:MM:SS``, no zone),
``hostname``, ``tests``, ``failures``, ``errors``, ``time`` (s) and holds, in this order,
``properties``, its ``testcase`` elements and ``system-out``, ``system-err``; a
``testcase`` has ``name``, ``classname``, ``time`` and at most one ``failure`` or
``error`` with a ``type`` and a ``message``, or a ``skipped`` with a ``message``.
"""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from xml.etree import ElementTree as ET

from .results import atomic_write


@dataclass
class Case:
    name: str
    classname: str
    time_s: float = 0.0
    failure: str | None = None       # the message of a failed test
    error: str | None = None         # the message of a test that could not run
    detail: str = ""                 # the element's text
    skipped: str | None = None       # why a test was not run (an interrupt)


@dataclass
class Suite:
    name: str
    cases: list
    time_s: float = 0.0
    timestamp: _dt.datetime | None = None
    properties: dict = field(default_factory=dict)
    out: str = ""
    err: str = ""


def _token(text: str) -> str:
    """An xs:token with at least one character: whitespace collapsed."""
    return " ".join(str(text).split()) or "-"


def _suite(parent, index: int, suite: Suite, package: str, host: str) -> None:
    failures = sum(1 for c in suite.cases if c.failure is not None and c.error is None)
    errors = sum(1 for c in suite.cases if c.error is not None)
    skipped = sum(1 for c in suite.cases if c.skipped is not None and c.error is None and c.failure is None)
    stamp = (suite.timestamp or _dt.datetime.now()).replace(microsecond=0, tzinfo=None)
    el = ET.SubElement(parent, "testsuite", {
        "package": _token(package), "id": str(index), "name": _token(suite.name),
        "timestamp": stamp.isoformat(timespec="seconds"), "hostname": host,
        "tests": str(len(suite.cases)), "failures": str(failures), "errors": str(errors),
        "skipped": str(skipped), "time": f"{suite.time_s:.3f}"})
    props = ET.SubElement(el, "properties")
    for key, value in suite.properties.items():
        ET.SubElement(props, "property", {"name": _token(key), "value": str(value)})
    for case in suite.cases:
        tc = ET.SubElement(el, "testcase", {"name": _token(case.name), "classname": _token(case.classname),
                                            "time": f"{case.time_s:.3f}"})
        if case.error is not None:
            ET.SubElement(tc, "error", {"type": "error", "message": case.error}).text = case.detail or case.error
        elif case.failure is not None:
            ET.SubElement(tc, "failure", {"type": "expectation", "message": case.failure}).text = \
                case.detail or case.failure
        elif case.skipped is not None:
            ET.SubElement(tc, "skipped", {"message": case.skipped})
    ET.SubElement(el, "system-out").text = suite.out
    ET.SubElement(el, "system-err").text = suite.err


def junit_document(suites, package: str = "pipo-cosim") -> ET.Element:
    import socket            # here: a run that writes no report does not pay for the import
    host = _token(socket.gethostname() or "localhost")
    root = ET.Element("testsuites")
    for i, suite in enumerate(suites):
        _suite(root, i, suite, package, host)
    return root


def write_junit(path, suites, package: str = "pipo-cosim") -> None:
    """Write the report (atomically)."""
    tree = ET.ElementTree(junit_document(suites, package))
    ET.indent(tree)
    atomic_write(path, lambda fh: tree.write(fh, encoding="UTF-8", xml_declaration=True), binary=True)
