"""The skip guard: the run fails when a test is skipped for any reason but an absent optional extra.

Every skipped (or xfailed) report, from a test's setup, call or teardown or from a module's
collection, is recorded; at the end of the session each one whose reason is not
``tests/_extras.py``'s "optional extra '<name>' absent" form, or names an extra that is installed,
is printed and the exit status becomes ``TESTS_FAILED``. Under pytest-xdist the workers' reports
reach these hooks in the controller process, which is where the verdict is made.
"""

from __future__ import annotations

from typing import Any

import pytest
from _extras import disallowed

_SKIPS: list[tuple[str, str]] = []  # (test id, skip reason), in report order
_BAD_KEY = pytest.StashKey[list[str]]()


def _skip_reason(report: Any) -> str:
    if hasattr(report, "wasxfail"):
        return f"xfail: {report.wasxfail}"
    longrepr = report.longrepr
    if isinstance(longrepr, (tuple, list)) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


def _record(report: Any) -> None:
    if report.skipped:
        _SKIPS.append((report.nodeid or str(report.fspath), _skip_reason(report)))


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Record skipped test reports (in the xdist controller: every worker's)."""
    _record(report)


def pytest_collectreport(report: pytest.CollectReport) -> None:
    """Record module-level skips (``allow_module_level=True``)."""
    _record(report)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Turn a passing run with a disallowed skip into a failing one (in the xdist controller only)."""
    if hasattr(session.config, "workerinput"):
        return
    bad = [f"{nodeid}: {text} -- {why}" for nodeid, text in _SKIPS if (why := disallowed(text))]
    session.config.stash[_BAD_KEY] = bad
    if bad and session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    """List the disallowed skips."""
    bad = config.stash.get(_BAD_KEY, [])
    if bad:
        terminalreporter.section("skip guard: disallowed skips", sep="=", red=True, bold=True)
        for line in bad:
            terminalreporter.write_line(line)
        terminalreporter.write_line(
            f"{len(bad)} disallowed skip(s): a test may skip only when an optional extra is absent "
            "(tests/_extras.py require_extra / needs_extra)"
        )
