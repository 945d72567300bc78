"""The benchmark rows of agents (entry-point group ehagym.bench_rows): registered, well formed."""

from __future__ import annotations

import math
from importlib.metadata import entry_points

from _extras import require_extra

require_extra("rl")


def test_rows_are_registered():
    eps = {e.name: e for e in entry_points(group="ehagym.bench_rows")}
    assert eps["agents"].value == "agents.bench:rows"
    from agents.bench import rows

    assert eps["agents"].load() is rows


def test_vecenv_rows_are_well_formed():
    from agents.bench import vecenv_rows

    out = vecenv_rows(quick=True, n_envs=2, base="pi")
    assert [r["batched"] for r in out[:2]] == [True, False]
    for r in out:
        assert r["group"] == "residual_vecenv" and r["n_envs"] == 2
        assert math.isfinite(r["value"]) and r["value"] > 0 and math.isfinite(r["value_wall"])
    assert out[0]["env_steps"] == out[1]["env_steps"] == 4 * 10 * 2
    assert out[2]["unit"] == "ratio"
    assert math.isclose(out[2]["value"], out[0]["value"] / out[1]["value"], rel_tol=1e-12)
