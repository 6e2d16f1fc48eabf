"""pytest plugin: scenario files with ``[[expect]]`` entries collected as tests.

Registered under the ``pytest11`` entry point, so installing pipo-cosim enables it:
``pytest scenarios/`` collects every ``*.toml`` file with expectations, one item per
expectation, named by its ``name`` (else its ``what``). Each scenario runs once, in the
pytest process, when its first selected item runs; each item then passes or fails with
the expectation's message (value and bound). ``-k`` selects on item and file names; every
item is marked ``expectation``, a golden comparison also ``golden``, and each of the
entry's ``tags`` is a marker too (``-m``). A file whose expectations name unknown measures
or signals, or a golden file that does not exist, is a collection error listing every
problem. ``--pipo-update-golden`` rewrites the golden files from the runs, as
``pipo-cosim test --update-golden``.

This module imports only the standard library and pytest until a scenario is collected.
"""
from __future__ import annotations

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

import pytest


def pytest_addoption(parser):
    parser.getgroup("pipo-cosim").addoption(
        "--pipo-update-golden", action="store_true",
        help="rewrite the golden files that scenario expectations name from their runs")


def pytest_configure(config):
    config.addinivalue_line("markers", "expectation: an [[expect]] entry of a pipo-cosim scenario file")
    config.addinivalue_line("markers", "golden: an [[expect]] comparing a run with a golden result")


def _has_expectations(path) -> bool:
    """Whether a .toml file is a scenario with expectations, to collect: one with a non-empty
    ``[[expect]]`` list, or one that is not valid TOML but holds a ``[[expect]]`` line (its
    collection then reports the file's problems: a broken test file is an error, never a
    test silently dropped). Other TOML files (pyproject.toml) are left alone."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:          # not UTF-8: collected where it means to be a test, to say so
        return any(line.strip().startswith(b"[[expect]]") for line in path.read_bytes().splitlines())
    except OSError:
        return False
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return any(line.strip().startswith("[[expect]]") for line in text.splitlines())
    return isinstance(doc.get("expect"), list) and bool(doc["expect"])


def pytest_collect_file(file_path, parent):
    if file_path.suffix == ".toml" and _has_expectations(file_path):
        return ScenarioFile.from_parent(parent, path=file_path)
    return None


class ExpectationFailed(AssertionError):
    """An expectation that did not hold: the message says by how much."""


class ScenarioFile(pytest.File):
    """A scenario file: checked at collection, run once for all its items."""

    _outcome = None

    def _update(self) -> bool:
        return bool(self.config.getoption("pipo_update_golden", False))

    def collect(self):
        from .cosim.assess import missing_goldens
        from .cosim.expectations import distinct_name
        from .cosim.errors import InputError
        from .studies.common import load_scenario, open_system
        try:
            scn = load_scenario(str(self.path))
            problems = [] if self._update() else missing_goldens(scn, "`pytest --pipo-update-golden`")
            with open_system(scn, build=True):
                pass
        except InputError as exc:
            raise self.CollectError("\n".join(f"{self.path.name}: {p}" for p in exc.problems)) from None
        if problems:
            raise self.CollectError("\n".join(f"{self.path.name}: {p}" for p in problems))
        names = [e.name for e in scn.expectations]
        for e in scn.expectations:
            name = distinct_name(e.name, e.index, names)
            item = ExpectationItem.from_parent(self, name=name, index=e.index, label=e.name)
            item.add_marker("expectation")
            if e.what.name == "golden":
                item.add_marker("golden")
            for tag in e.tags:
                self.config.addinivalue_line("markers", f"{tag}: a tag of scenario expectations")
                item.add_marker(tag)
            yield item

    def outcome(self) -> dict:
        """The run and its expectations' outcomes (``studies.scenario_tests.run_target``)."""
        if self._outcome is None:
            from .studies.scenario_tests import run_target
            self._outcome = run_target(str(self.path), None, self._update())
        return self._outcome


class ExpectationItem(pytest.Item):
    def __init__(self, *, index: int, label: str, **kwargs):
        super().__init__(**kwargs)
        self.index, self.label = index, label

    def runtest(self):
        run = self.parent.outcome()
        found = [e for e in run["expectations"] if e.get("index") == self.index]
        if not found:
            raise ExpectationFailed(f"the scenario did not run ({run['status']}): {run.get('error')}")
        e = found[0]
        if not e["passed"]:
            raise ExpectationFailed(f"{e['message']}\n  value: {e['value']!r}; bound: {e['bound']}")

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, ExpectationFailed):
            return f"{self.parent.path.name}: {self.label}: {excinfo.value}"
        return super().repr_failure(excinfo, style)

    def reportinfo(self):
        return self.path, None, f"{self.parent.path.name}: {self.label}"
