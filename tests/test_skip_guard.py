"""The skip guard of tests/conftest.py, run on small test files in a scratch folder (also under xdist)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

# an extra whose module does not exist and one whose module always does (pytest itself)
FAKE_EXTRAS = 'EXTRAS["nothere"] = ("ehagym_no_such_module",)\nEXTRAS["present"] = ("pytest",)\n'

SKIP = "import pytest\n\ndef test_a():\n    pytest.skip({!r})\n"
REQUIRE = "from _extras import require_extra\n\ndef test_a():\n    require_extra({!r})\n"

#: test file -> exit status the guard must give the run
CASES = {
    "arbitrary_skip": (SKIP.format("not ready"), 1),
    "skipif_mark": ("import pytest\n\n@pytest.mark.skipif(True, reason='later')\ndef test_a():\n    pass\n",
                    1),
    "xfail": ("import pytest\n\n@pytest.mark.xfail(reason='known')\ndef test_a():\n    assert False\n", 1),
    "module_skip": ("import pytest\n\npytest.skip('no', allow_module_level=True)\n", 1),
    "absent_extra": (REQUIRE.format("nothere"), 0),
    "absent_extra_mark": ("from _extras import needs_extra\n\n@needs_extra('nothere')\ndef test_a():\n"
                          "    assert False\n", 0),
    "absent_extra_module": ("from _extras import require_extra\n\nrequire_extra('nothere')\n\n"
                            "def test_a():\n    assert False\n", 0),
    "installed_extra_claimed_absent": (
        SKIP.format("optional extra 'present' absent (no module pytest): pip install 'ehagym[present]'"), 1),
    "installed_extra_required": (REQUIRE.format("present"), 0),
}


def _run(tmp_path: Path, body: str, *args: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "conftest.py").write_text((HERE / "conftest.py").read_text())
    (tmp_path / "_extras.py").write_text((HERE / "_extras.py").read_text() + "\n" + FAKE_EXTRAS)
    (tmp_path / "test_case.py").write_text(body)
    (tmp_path / "test_other.py").write_text("def test_passes():\n    pass\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTEST_ADDOPTS", "PYTEST_XDIST_WORKER")}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", *args],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120,
    )


@pytest.mark.parametrize("case", sorted(CASES))
def test_guard_fails_a_run_with_a_disallowed_skip(tmp_path: Path, case: str) -> None:
    body, want = CASES[case]
    out = _run(tmp_path, body)
    text = out.stdout + out.stderr
    assert out.returncode == want, text
    assert ("disallowed skip" in text) == (want != 0), text


@pytest.mark.parametrize("case", ["arbitrary_skip", "module_skip", "absent_extra", "absent_extra_module"])
def test_guard_works_under_xdist(tmp_path: Path, case: str) -> None:
    body, want = CASES[case]
    out = _run(tmp_path, body, "-n", "2")
    text = out.stdout + out.stderr
    assert out.returncode == want, text
    assert ("disallowed skip" in text) == (want != 0), text
    if want:
        assert "test_case.py" in text  # the report names the skipped test


def test_a_failing_run_stays_failing(tmp_path: Path) -> None:
    out = _run(tmp_path, SKIP.format("x") + "\n\ndef test_b():\n    assert False\n")
    assert out.returncode == 1, out.stdout


def test_unknown_extra_is_an_error() -> None:
    from _extras import missing

    with pytest.raises(KeyError, match="unknown optional extra"):
        missing("gpu")
