"""The ranking rule, its statistics and the verdict file, on synthetic per-plant data."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from ehagym.evaluation import stats
from ehagym.evaluation.verdicts import (
    FINAL_ACTUATOR_KEYS,
    NOT_SEPARATED,
    PerPlant,
    build_verdict,
    compare_family,
    load_per_plant,
    load_verdict,
    recompute_verdicts,
    restarts_winner,
    save_per_plant,
    save_verdict,
    validate_verdict,
)

N = 200
SEEDS = np.arange(900_000, 900_000 + N, dtype=np.int64)


def per_plant(J, *, rmse=None, failed=None, feasible=None, name="x"):
    """A PerPlant whose per-actuator values are ``rmse`` (n, 2) for every key."""
    J = np.asarray(J, dtype=float)
    failed = np.zeros(N, bool) if failed is None else np.asarray(failed, bool)
    feasible = np.ones(N, bool) if feasible is None else np.asarray(feasible, bool)
    rmse = np.full((N, 2), 1e-3) if rmse is None else np.asarray(rmse, dtype=float)
    act = {k: np.where(failed[:, None], np.nan, rmse) for k in FINAL_ACTUATOR_KEYS}
    return PerPlant(seeds=SEEDS, feasible=feasible, failed=failed, J=J, actuator=act, controller=name)


def restarts(*js):
    return [{"seed": i, "selection_J": float(j)} for i, j in enumerate(js)]


def standard(rng, n=N):
    """A sample with mean exactly 0 and standard deviation 1."""
    z = rng.standard_normal(n)
    return (z - z.mean()) / z.std()


def row(rows, metric="J", actuator=None, a="A", b="B"):
    (r,) = [r for r in rows if (r["a"], r["b"], r["metric"], r["actuator"]) == (a, b, metric, actuator)]
    return r


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def test_ci_excludes_zero_but_restarts_overlap_is_not_separated(rng):
    base = 10.0 + rng.standard_normal(N)
    pp = {"A": per_plant(base), "B": per_plant(base + 1.0 + 0.1 * standard(rng))}
    rows = compare_family(pp, {"A": restarts(1.0, 1.5), "B": restarts(1.4, 1.6)}, metrics=["J"])
    r = row(rows)
    assert r["ci"][0] > 0.0 and r["ci_winner"] == "a"
    assert r["restarts_separated"] is False and r["restarts_winner"] is None
    assert r["verdict"] == NOT_SEPARATED


def test_clear_win_names_the_winner_on_either_side(rng):
    base = 10.0 + rng.standard_normal(N)
    worse = base + 1.0 + 0.1 * standard(rng)
    r = row(compare_family({"A": per_plant(base), "B": per_plant(worse)},
                           {"A": restarts(1.0, 1.2), "B": restarts(1.4, 1.6)}, metrics=["J"]))
    assert r["verdict"] == "a" and r["restarts_separated"] is True
    assert r["diff_b_minus_a"] == pytest.approx(1.0)
    r = row(compare_family({"A": per_plant(worse), "B": per_plant(base)},
                           {"A": restarts(1.4, 1.6), "B": restarts(1.0, 1.2)}, metrics=["J"]))
    assert r["verdict"] == "b" and r["ci"][1] < 0.0


def test_restarts_alone_do_not_separate(rng):
    base = 10.0 + rng.standard_normal(N)
    pp = {"A": per_plant(base), "B": per_plant(base + standard(rng))}  # mean difference exactly 0
    r = row(compare_family(pp, {"A": restarts(1.0, 1.2), "B": restarts(1.4, 1.6)}, metrics=["J"]))
    assert r["restarts_winner"] == "a" and r["ci_winner"] is None
    assert r["ci"][0] < 0.0 < r["ci"][1] and r["p_value"] > 0.5
    assert r["verdict"] == NOT_SEPARATED


def test_identical_controllers_are_not_separated_on_any_metric(rng):
    base = 10.0 + rng.standard_normal(N)
    pp = {"A": per_plant(base), "B": per_plant(base.copy())}
    rows = compare_family(pp, {"A": restarts(1.0), "B": restarts(2.0)})
    assert len(rows) == 8  # J, 3 metrics x 2 actuators, failed_share
    for r in rows:
        assert r["verdict"] == NOT_SEPARATED and r["p_value"] == 1.0 and r["ci"] == [0.0, 0.0]


def test_holm_removes_a_borderline_single_test_win(rng):
    base = 10.0 + rng.standard_normal(N)
    pp = {"A": per_plant(base), "B": per_plant(base + 0.15 + standard(rng))}  # z ~ 2.1
    rs = {"A": restarts(1.0), "B": restarts(2.0)}
    single = row(compare_family(pp, rs, metrics=["J"]))
    assert 0.005 < single["p_value"] < 0.05 and single["ci_level"] == pytest.approx(0.95)
    assert single["verdict"] == "a"
    family = row(compare_family(pp, rs))  # the seven other comparisons are exact ties
    assert family["p_value"] == single["p_value"]
    assert family["p_holm"] == pytest.approx(8 * single["p_value"]) and family["p_holm"] > 0.05
    assert family["ci_level"] == pytest.approx(1.0 - 0.05 / 8)
    assert family["ci"][0] < 0.0 and family["verdict"] == NOT_SEPARATED


def test_holm_step_down():
    r = stats.holm([0.001, 0.2, 0.012, 0.04], alpha=0.05)
    np.testing.assert_allclose(r.p_adjusted, [0.004, 0.2, 0.036, 0.08])
    assert r.rejected.tolist() == [True, False, True, False]
    np.testing.assert_allclose(r.alpha_test, [0.05 / 4, 0.05 / 2, 0.05 / 3, 0.05 / 2])


def test_bootstrap_p_value_floor_and_ci_agree_with_the_rejection(rng):
    idx = stats.bootstrap_indices(N, 10_000, seed=3)
    means = stats.paired_bootstrap_means(5.0 + rng.standard_normal(N), idx)
    assert stats.bootstrap_p_value(means) == pytest.approx(1.0 / 10_001)
    # over many data sets, "CI at level 1 - a excludes 0" and "p <= a" agree
    for shift in np.linspace(0.0, 0.3, 13):
        m = stats.paired_bootstrap_means(shift + standard(rng), idx)
        lo, hi = stats.percentile_ci(m, 0.95)
        assert (stats.bootstrap_p_value(m) <= 0.05) == (lo > 0.0 or hi < 0.0)


def test_tracking_metrics_use_the_plants_both_finish_and_failures_get_their_own_test(rng):
    fail_b = np.zeros(N, bool)
    fail_b[:30] = True
    fail_a = np.zeros(N, bool)
    fail_a[25:28] = True
    feasible = np.ones(N, bool)
    feasible[-5:] = False
    rmse = 1e-3 * (1.0 + 0.1 * rng.random((N, 2)))
    pp = {"A": per_plant(np.ones(N), rmse=rmse, failed=fail_a, feasible=feasible),
          "B": per_plant(np.ones(N), rmse=rmse + 1e-4, failed=fail_b, feasible=feasible)}
    rows = compare_family(pp, {"A": restarts(1.0), "B": restarts(2.0)})
    r = row(rows, "rmse", 1)
    assert r["n_plants"] == N - 5 - 30 and r["diff_b_minus_a"] == pytest.approx(1e-4)
    assert r["verdict"] == "a"
    f = row(rows, "failed_share")
    assert f["n_plants"] == N - 5 and f["diff_b_minus_a"] == pytest.approx(27 / (N - 5))
    assert f["verdict"] == "a"


def test_restarts_winner():
    assert restarts_winner(restarts(1.0, 1.1), restarts(1.2)) == "a"
    assert restarts_winner(restarts(1.3), restarts(1.0, 1.2)) == "b"
    assert restarts_winner(restarts(1.0, 1.2), restarts(1.2)) is None  # a tie does not beat


# ---- the verdict file -------------------------------------------------------------------------------------


PROTOCOL = {"restarts": 2, "trials_per_restart": 200, "batch": 8, "train_seeds": [100_000, 100_032],
            "selection_seeds": [300_000, 300_096], "final_seeds": [900_000, 900_200],
            "limits": {"saturation_share": 0.05, "tv": 1000.0}}


@pytest.fixture
def files(tmp_path, rng):
    """Three controllers' per-plant files and their verdict."""
    base = 10.0 + rng.standard_normal(N)
    rmse = 1e-3 * (1.0 + 0.1 * rng.random((N, 2)))
    fail = np.zeros(N, bool)
    fail[:4] = True
    pps = {"qlf_dob": per_plant(base, rmse=rmse, name="qlf_dob"),
           "pi": per_plant(base + 2.0 + 0.3 * standard(rng), rmse=rmse * 1.2, name="pi"),
           "blf_dsc": per_plant(base + 0.05 * standard(rng), rmse=rmse * 1.001, failed=fail, name="blf_dsc")}
    sel = {"pi": restarts(3.0, 3.2), "qlf_dob": restarts(1.0, 1.1), "blf_dsc": restarts(1.05, 1.2)}
    ctrls = {}
    for n, pp in pps.items():
        save_per_plant(pp, tmp_path / f"{n}.json")
        ctrls[n] = {"config": f"config:controllers/tuned/bench/{n}.yaml", "restarts": sel[n],
                    "per_plant": f"{n}.json"}
    verdict = build_verdict("bench", PROTOCOL, ctrls, pps, seed=7)

    def loader(path):
        return load_per_plant(tmp_path / path)

    return verdict, loader, pps


def test_verdict_file_round_trip_and_schema(files, tmp_path):
    verdict, loader, pps = files
    assert verdict["protocol"]["resamples"] == 10_000 and verdict["protocol"]["resample_seed"] == 7
    assert verdict["protocol"]["correction"]["family_size"] == len(verdict["pairs"]) == 3 * 8
    assert {p["verdict"] for p in verdict["pairs"]} >= {"a", "b", NOT_SEPARATED}
    save_verdict(verdict, tmp_path / "bench.json")
    assert load_verdict(tmp_path / "bench.json") == json.loads(json.dumps(verdict))
    for n, pp in pps.items():
        back = loader(f"{n}.json")
        assert np.array_equal(back.J, pp.J) and back.to_dict() == pp.to_dict()
    assert verdict["controllers"]["blf_dsc"]["final"]["failed_share"] == pytest.approx(4 / N)


def test_same_seed_is_bit_for_bit(files):
    verdict, _, pps = files
    ctrls = {n: {k: v for k, v in c.items() if k != "final"} for n, c in verdict["controllers"].items()}
    again = build_verdict("bench", PROTOCOL, ctrls, pps, seed=7)
    assert json.dumps(again) == json.dumps(verdict)
    other = build_verdict("bench", PROTOCOL, ctrls, pps, seed=8)
    assert [p["ci"] for p in other["pairs"]] != [p["ci"] for p in verdict["pairs"]]


@pytest.mark.parametrize("path", [("pairs",), ("protocol", "resamples"), ("controllers", "pi", "per_plant"),
                                  ("controllers", "pi", "final", "tv"), ("pairs", 0, "verdict"),
                                  ("pairs", 3, "ci")])
def test_validator_rejects_a_missing_key(files, path):
    verdict, _, _ = files
    bad = copy.deepcopy(verdict)
    node = bad
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]
    with pytest.raises(ValueError, match=repr(path[-1]) if path[-1] != "pairs" else "pairs"):
        validate_verdict(bad)


def test_validator_rejects_wrong_values(files):
    verdict, _, _ = files
    for edit in (lambda d: d["pairs"][0].update(verdict="A"), lambda d: d["pairs"][0].update(actuator=None,
                 metric="rmse"), lambda d: d["protocol"].update(resamples=999),
                 lambda d: d["controllers"]["pi"]["restarts"].pop()):
        bad = copy.deepcopy(verdict)
        edit(bad)
        with pytest.raises(ValueError):
            validate_verdict(bad)


def test_recompute_accepts_the_file_and_finds_a_hand_edit(files):
    verdict, loader, _ = files
    assert recompute_verdicts(verdict, loader) == []
    i = next(i for i, p in enumerate(verdict["pairs"]) if p["verdict"] == NOT_SEPARATED)
    edited = copy.deepcopy(verdict)
    edited["pairs"][i]["verdict"] = "a"
    (msg,) = recompute_verdicts(edited, loader)
    assert "verdict" in msg
    edited = copy.deepcopy(verdict)
    edited["pairs"][0]["diff_b_minus_a"] *= 1.01
    edited["controllers"]["pi"]["final"]["J"] -= 0.5
    assert len(recompute_verdicts(edited, loader)) == 2
    edited = copy.deepcopy(verdict)
    del edited["pairs"][5]
    assert any("missing" in m for m in recompute_verdicts(edited, loader))
