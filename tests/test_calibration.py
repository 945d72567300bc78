"""The bench_real calibration: the residual, the ratios to the paper, the fit's records, the preset file."""

from __future__ import annotations

import math

import pytest

from ehagym.evaluation import calibration as cal
from ehagym.evaluation.seeds import EVALUATION_SEEDS, check_disjoint
from ehagym.physics.params import load_yaml, params_from_dict
from ehagym.scenario.effects import EffectsConfig


def test_the_paper_row_has_residual_zero_and_unit_ratios():
    row = cal.paper_row("PI")
    assert row["e_max_mm"] == [3.69, 3.41] and row["x3bar_max_bar"] == [41.92, 27.37]
    assert cal.residual(row) == 0.0
    r = cal.ratios(row, "PI")
    assert all(v == [1.0, 1.0] for k, v in r.items() if k in cal.INDICES)
    assert r["mean_abs_log_ratio"] == 0.0


def test_the_residual_is_the_rms_log_ratio_over_the_targets():
    row = cal.paper_row("PI")
    row["e_max_mm"] = [2 * 3.69, 3.41]  # one target off by a factor 2
    row["mu_e_mm"] = [5.0, 5.0]  # not a target
    assert cal.residual(row) == pytest.approx(math.log(2.0) / math.sqrt(6))
    row["sigma_e_mm"] = [None, 1.49]  # a failed episode
    assert cal.residual(row) == math.inf


def test_fit_and_report_seeds_stay_apart_from_every_evaluation():
    check_disjoint(fit=cal.FIT_SEEDS, rows=cal.REPORT_SEEDS)
    assert cal.REPORT_SEEDS == EVALUATION_SEEDS["bench_real_rows"]
    with pytest.raises(ValueError, match="overlap"):
        cal.fit(1, 1, seeds=[9000])  # a reported row's seed cannot be fitted on


def test_a_small_fit_keeps_every_trial_and_the_best_inside_its_uncertainty_set(tmp_path):
    doc = cal.fit(2, 1, batch=2, free={"dead_band": (1e-3, 2e-2)}, seeds=cal.FIT_SEEDS[:1])
    assert len(doc["trials"]) == 2 and doc["uncertainty"]["n_within"] >= 1
    best = min(doc["trials"], key=lambda t: t["residual"])
    assert doc["residual"] == best["residual"] == cal.residual(doc["fit_row"])
    lo, hi = doc["uncertainty"]["span"]["dead_band"]
    assert lo <= doc["parameters"]["dead_band"] <= hi
    assert 1e-3 <= doc["parameters"]["dead_band"] <= 2e-2
    cal.write_preset(doc["parameters"], tmp_path / "p.yaml")
    got = params_from_dict(EffectsConfig, load_yaml(tmp_path / "p.yaml"))
    assert got == EffectsConfig(**doc["parameters"])


def _committed() -> dict:
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "results" / "bench_real" / "calibration.json"
    return json.loads(path.read_text(encoding="utf-8"))


def test_the_committed_fit_is_the_shipped_preset_and_its_numbers_recompute():
    from ehagym.scenario.effects import PRESETS

    d = _committed()
    assert d["calibrated_on"] == "pi" and d["sensors"] == "bench"
    assert d["parameters"] == PRESETS["bench_real"].to_dict() == d["fit"]["parameters"]
    fit = d["fit"]
    assert len(fit["free"]) <= 2 * len(cal.TARGETS)  # no more free parameters than targets
    ok = [t for t in fit["trials"] if t["residual"] is not None]
    best = min(ok, key=lambda t: t["residual"])
    assert fit["residual"] == best["residual"] == pytest.approx(cal.residual(fit["fit_row"]), rel=1e-12)
    within = [t for t in ok if t["residual"] <= fit["residual"] + fit["noise"]]
    assert fit["uncertainty"]["n_within"] == len(within)
    for k, (lo, hi) in fit["free"].items():
        assert lo <= d["parameters"][k] <= hi
        span = fit["uncertainty"]["span"][k]
        assert span == [min(t["parameters"][k] for t in within), max(t["parameters"][k] for t in within)]
    assert d["paper"] == {c: cal.paper_row(col) for c, col in cal.COLUMN.items()}
    for lab, row in (d.get("rows") or {}).items():  # the predicted rows and their distance to the paper
        if "failed" not in row:
            assert row["vs_paper"] == cal.ratios(row, cal.COLUMN[row["controller"]]), lab
