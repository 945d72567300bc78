"""``ehagym reproduce``'s Table II with the compiled laws against the same with the Python reference laws.

Runs the reproduction twice in this process (``workers=1``, no figures): once with the package's
compiled controllers, once with every controller built from ``tests/reference_laws`` (the laws in
Python floats), and compares every cell of the two ``table2.json``. Prints JSON: the number of
cells, how many differ, the largest relative difference. Usage::

    .venv/bin/python tests/reference_laws/compare_table2.py [OUT_DIR]
"""

import json
import math
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))  # reference_laws is a tests/ helper

import agents.base as base  # noqa: E402
from ehagym.evaluation.reproduce import reproduce  # noqa: E402
from reference_laws.base import build_reference  # noqa: E402


def cells(a, b, path=""):
    """``(n, n_differing, worst_relative)`` over the numeric leaves of two table2 settings."""
    if isinstance(a, dict):
        out = [0, 0, 0.0]
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out[0] += 1
                out[1] += 1
                out[2] = math.inf
                continue
            n, d, w = cells(a[k], b[k], f"{path}/{k}")
            out = [out[0] + n, out[1] + d, max(out[2], w)]
        return tuple(out)
    if isinstance(a, float) and isinstance(b, float):
        if a == b or (math.isnan(a) and math.isnan(b)):
            return 1, 0, 0.0
        rel = abs(a - b) / max(abs(b), 1e-300)
        return 1, int(rel > 1e-12), rel
    return 1, int(a != b), 0.0 if a == b else math.inf


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="table2_"))
    reproduce(out / "compiled", workers=1, figures=False)
    compiled_build = base.build_controller
    base.build_controller = build_reference  # make_controller builds the Python reference laws
    try:
        reproduce(out / "reference", workers=1, figures=False)
    finally:
        base.build_controller = compiled_build
    a = json.loads((out / "compiled" / "table2.json").read_text(encoding="utf-8"))
    b = json.loads((out / "reference" / "table2.json").read_text(encoding="utf-8"))
    n, d, w = cells(a["setting"], b["setting"])
    res = {"out": str(out), "cells": n, "differing_beyond_1e-12": d, "worst_relative": w}
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
