"""Duplicated code outside tests/: pylint's duplicate-code check at 6 lines finds at most a few pairs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the most pairs of 6+ similar lines allowed in the packages and scripts (tests' oracles mirror on purpose)
MAX_PAIRS = 5


def _pairs(min_lines: int = 6) -> list[str]:
    res = subprocess.run(
        [sys.executable, "-m", "pylint", "--recursive=y", "--disable=all", "--enable=duplicate-code",
         f"--min-similarity-lines={min_lines}", "--score=n",
         "ehagym", "agents", "benchmarks", "docs/claims.py"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert "Traceback" not in res.stderr, res.stderr[-2000:]
    blocks = res.stdout.split("R0801")[1:]
    return [" <-> ".join(f"{m}:{r}" for m, r in re.findall(r"^==([\w.]+):\[(\d+:\d+)\]", b, re.M))
            for b in blocks]


def test_at_most_a_few_duplicated_blocks():
    pairs = _pairs()
    assert len(pairs) <= MAX_PAIRS, "\n".join(pairs)
    # the scan sees duplicates at all: at 3 lines it reports more pairs than at 6, each with two places
    short = _pairs(3)
    assert len(short) > len(pairs) and all(" <-> " in p for p in short)
