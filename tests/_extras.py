"""Optional extras of the package and the one allowed way for a test to skip: an absent extra.

``require_extra("rl")`` (inside a test, or at module level) and ``@needs_extra("ray")`` (a mark)
skip with the reason ``optional extra 'rl' absent (...): pip install 'ehagym[rl]'`` when a module
of that extra cannot be found. ``tests/conftest.py`` fails the run for every other skip, and for
an "extra absent" skip whose extra is in fact installed.

An extra is absent when one of its modules is not installed (``importlib.util.find_spec`` finds
nothing); a module that is installed but fails to import is a broken install, and the test runs
and fails.
"""

from __future__ import annotations

import importlib.util
import re

import pytest

#: the optional extras of ``pyproject.toml`` the tests use, with the modules each provides
EXTRAS: dict[str, tuple[str, ...]] = {
    "rl": ("stable_baselines3", "torch"),
    "ray": ("ray",),
    "render": ("pygame", "imageio"),
    "bench": ("gym_electric_motor",),
}

#: how an allowed skip reason reads; the guard recognises it with :data:`REASON_RE`
REASON = "optional extra '{extra}' absent ({why}): pip install 'ehagym[{extra}]'"
REASON_RE = re.compile(r"optional extra '([a-z_]+)' absent \(")


def missing(extra: str) -> str:
    """Why ``extra`` is absent (``''`` when it is installed).

    Raises
    ------
    KeyError
        ``extra`` is not one of :data:`EXTRAS`.
    """
    if extra not in EXTRAS:
        raise KeyError(f"unknown optional extra {extra!r}; known: {sorted(EXTRAS)}")
    gone = [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]
    if gone:
        return "no module " + ", ".join(gone)
    return ""


def reason(extra: str) -> str:
    """The skip reason for an absent ``extra`` (``''`` when it is installed)."""
    why = missing(extra)
    return REASON.format(extra=extra, why=why) if why else ""


def require_extra(extra: str) -> None:
    """Skip the calling test (or module, at module level) when ``extra`` is absent."""
    why = reason(extra)
    if why:
        pytest.skip(why, allow_module_level=True)


def needs_extra(extra: str) -> pytest.MarkDecorator:
    """A ``skipif`` mark that skips when ``extra`` is absent."""
    why = reason(extra)
    return pytest.mark.skipif(bool(why), reason=why or f"optional extra {extra!r} installed")


def disallowed(reason_text: str) -> str:
    """Why a skip with ``reason_text`` breaks the rule (``''`` when it is an absent extra's skip)."""
    m = REASON_RE.search(reason_text)
    if m is None:
        return "not an optional extra's skip (use tests/_extras.py require_extra / needs_extra)"
    extra = m.group(1)
    if extra not in EXTRAS:
        return f"unknown optional extra {extra!r}"
    if not missing(extra):
        return f"optional extra {extra!r} is installed"
    return ""
