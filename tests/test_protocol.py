"""The verdict protocol end to end on a small budget, its plant sets and the actuator limits."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest

from ehagym.evaluation import verdicts
from ehagym.evaluation.seeds import EVALUATION_SEEDS, TRAIN_SEED_BASE, check_unregistered
from ehagym.evaluation.tuning import protocol as P
from ehagym.evaluation.tuning.objective import TV_LIMIT, TuneSettings, constraints, is_feasible
from ehagym.evaluation.tuning.plants import CORNERS

SMALL = {"episode_length": 0.6, "transient": 0.1, "n_random": 1, "rescore_plants": 5, "rescore_length": 0.6,
         "top_k": 2, "n_startup": 2, "batch": 2}


def test_plant_sets_are_disjoint_registered_and_checked(monkeypatch):
    st = P.settings(SMALL)
    sets = P.plant_sets(st, n_final=6)
    seeds = {k: {p.seed for p in v} for k, v in sets.items()}
    assert not seeds["train"] & seeds["selection"]
    assert not seeds["final"] & (seeds["train"] | seeds["selection"])
    assert seeds["final"] <= set(EVALUATION_SEEDS["protocol_final"])
    with pytest.raises(ValueError, match="tuning seeds and evaluation seeds 'protocol_final' overlap"):
        check_unregistered(**{"tuning seeds": [P.FINAL_SEED_BASE + 3]})
    monkeypatch.setattr(P, "SELECTION_SEED_BASE", TRAIN_SEED_BASE)
    with pytest.raises(ValueError, match="share seeds"):
        P.plant_sets(st, n_final=6)


def test_full_protocol_settings_meet_the_minimums():
    st = P.settings()
    assert P.RESTARTS >= 5 and 200 <= P.TRIALS <= 300 and P.N_FINAL >= 200 and P.N_SELECTION >= 96
    assert st.n_random + 1 + len(CORNERS) == P.N_TRAIN >= 32
    assert st.limits and st.sampler == "tpe"


def _cost(sat: float, tv: float, failed: bool = False) -> dict:
    return {"failed": failed, "cost": 1.0, "tv": tv, "pressure": 0.0, "tv_max": tv, "saturation": sat}


def test_a_relay_is_infeasible_and_a_tracking_law_is_not():
    st = TuneSettings()
    relay = constraints([_cost(0.02, 100.0), _cost(0.997, 5000.0)], st)
    assert relay[0] > 0 and relay[1] > 0
    assert constraints([_cost(0.01, 40.0), _cost(0.0, 500.0)], st) == pytest.approx(
        [0.01 - 0.05, 500.0 - TV_LIMIT])
    assert max(constraints([_cost(1.0, 9e3, failed=True)], st)) <= 0  # a failed plant is J's matter
    assert TV_LIMIT == pytest.approx(4 * 10.0 / (2 * math.pi * 0.012))
    assert not is_feasible(SimpleNamespace(user_attrs={"constraints": relay}))
    assert is_feasible(SimpleNamespace(user_attrs={}))


def test_protocol_end_to_end_gives_a_verdict_the_rule_recomputes(tmp_path):
    ctrls = ["pi", "blf_dsc"]
    out, vdir = tmp_path / "proto", tmp_path / "verdicts"
    doc = P.run_studies("ideal", out, controllers=ctrls, restarts=2, n_trials=4, overrides=SMALL)
    assert [r["seed"] for r in doc["studies"]["pi"]] == [0, 1]
    sel = P.run_selection("ideal", out, controllers=ctrls, restarts=2, n_trials=4, overrides=SMALL)
    assert all(len(sel["controllers"][c]["restarts"]) == 2 for c in ctrls)
    assert (out / "pi" / "winner.yaml").read_text().startswith("# pi: the verdict protocol's winner")
    v = P.run_final("ideal", out, vdir, controllers=ctrls, overrides=SMALL, n_final=8)
    verdicts.validate_verdict(v)
    assert json.loads((vdir / "ideal.json").read_text()) == v
    assert verdicts.recompute_verdicts(v, lambda p: verdicts.load_per_plant(p)) == []
    assert {p["metric"] for p in v["pairs"]} == {"J", "rmse", "e_max", "sigma_e", "failed_share"}
    assert set(v["protocol"]["final_seeds"]).isdisjoint(v["protocol"]["selection_seeds"])
    # a hand edit of a verdict is caught
    v["pairs"][0]["verdict"] = "b" if v["pairs"][0]["verdict"] != "b" else "a"
    assert verdicts.recompute_verdicts(v, lambda p: verdicts.load_per_plant(p))
    with pytest.raises(ValueError, match="missing"):
        P.run_selection("ideal", out, controllers=ctrls, restarts=2, n_trials=5, overrides=SMALL)
