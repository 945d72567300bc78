"""Failure analysis of the harness: when, which actuator, why, what saturated first; summaries; old files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import standin  # noqa: F401  (registers standin:ToyEHA-v0)
from standin import FailingController

from ehagym.evaluation import failures as F
from ehagym.evaluation import metrics as M
from ehagym.evaluation.runner import EpisodeResult, evaluate, failure_clusters, headline, summarize_controller

DATA = Path(__file__).resolve().parent / "data"
ARM = "ehagym/HydraulicArm-v0"
U_MAX = np.array([10.0, 10.0])
P_R = np.array([2e5, 2e5])


def _trace(n: int = 10) -> F.FailureTrace:
    z = np.zeros((n, 2))
    return F.FailureTrace(dt=0.01, u=z.copy(), x3bar_upper=z - 1e5, x3bar_lower=z - 1e5,
                          p_a=z + 20e5, p_b=z + 10e5, cavitation=z - 1e5, end_stop=z - 1e-3)


def test_first_saturation_is_the_earliest_kind_on_any_actuator():
    tr = _trace()
    tr.u[6, 0] = 10.0                 # valve (0) at t = 0.07
    tr.u[8, 1] = -10.0                # valve (1) at t = 0.09
    tr.x3bar_upper[4:, 1] = 0.0       # load pressure at the upper bound (1) at t = 0.05
    tr.p_a[7, 0] = 39.7e5             # within 1 % of (40 - 2) bar of the supply at t = 0.08
    tr.p_b[9, 1] = 2.3e5              # return (1) at t = 0.10
    tr.end_stop[-1] = [2e-4, 5e-4]    # the forearm is deeper in its stop
    fa = F.analyze_failure(tr, "end_stop", u_max=U_MAX, p_s=40e5, p_r=P_R)
    assert fa.reason == "end_stop" and fa.actuator == 1 and fa.t == pytest.approx(0.10)
    assert fa.first_saturation == F.Saturation("x3bar_upper", 1, pytest.approx(0.05))
    got = [(s.kind, s.actuator, round(s.t, 6)) for s in fa.saturations]
    assert got == [("x3bar_upper", 1, 0.05), ("valve", 0, 0.07), ("supply", 0, 0.08), ("valve", 1, 0.09),
                   ("return", 1, 0.1)]
    # just outside the tolerances: nothing
    tr = _trace()
    tr.u[3, 0] = 9.999
    tr.p_a[3, 0] = 40e5 - 0.381e5
    tr.p_b[3, 1] = 2e5 + 0.381e5
    tr.x3bar_lower[3, 0] = -1e-6
    fa = F.analyze_failure(tr, "cavitation", u_max=U_MAX, p_s=40e5, p_r=P_R)
    assert fa.first_saturation is None and fa.saturations == ()
    # cavitation: the actuator with the lowest chamber pressure at the last step
    tr.cavitation[-1] = [3e4, 1e4]
    assert F.analyze_failure(tr, "cavitation", u_max=U_MAX, p_s=40e5, p_r=P_R).actuator == 0


def test_ties_follow_the_kind_order_then_the_actuator():
    tr = _trace()
    tr.p_b[2, 0] = 2e5
    tr.u[2, 1] = 10.0
    tr.u[2, 0] = -10.0
    fa = F.analyze_failure(tr, "non_finite", u_max=U_MAX, p_s=40e5, p_r=P_R)
    assert [(s.kind, s.actuator) for s in fa.saturations] == [("valve", 0), ("valve", 1), ("return", 0)]
    assert fa.actuator is None


def test_missing_signals_and_bad_arguments():
    tr = F.FailureTrace(dt=0.01, u=np.array([[10.0]]))
    fa = F.analyze_failure(tr, "controller_error", u_max=np.array([10.0]), p_s=None, p_r=None)
    assert fa.first_saturation == F.Saturation("valve", 0, 0.01)
    empty = F.analyze_failure(F.FailureTrace(dt=0.01), "controller_error", u_max=U_MAX, p_s=None, p_r=None)
    assert empty.t == 0.0 and empty.first_saturation is None
    with pytest.raises(ValueError, match="reason must be one of"):
        F.analyze_failure(tr, "boom", u_max=U_MAX, p_s=None, p_r=None)
    with pytest.raises(ValueError, match="chamber_tolerance"):
        F.analyze_failure(tr, "end_stop", u_max=U_MAX, p_s=None, p_r=None, chamber_tolerance=0.7)


def test_failure_reason_classification():
    assert F.failure_reason("the plant terminated (end_stop) at ...", "end_stop") == "end_stop"
    assert F.failure_reason("controller raised at step 5: RuntimeError: boom", None) == "controller_error"
    assert F.failure_reason("controller could not be built: ...", None) == "controller_error"
    msg = "controller returned a non-finite action [nan] at step 5"
    assert F.failure_reason(msg, None) == "non_finite_action"
    assert F.failure_reason("non-finite plant signal at step 3 (the plant diverged)", None) == "non_finite"
    assert F.failure_reason("no metrics: window", None) == "no_metrics"


def test_analysis_round_trips():
    fa = F.FailureAnalysis("end_stop", 0.261, 0, F.Saturation("x3bar_upper", 0, 0.006),
                           (F.Saturation("x3bar_upper", 0, 0.006), F.Saturation("valve", 0, 0.054)))
    assert F.FailureAnalysis.from_dict(json.loads(json.dumps(fa.as_dict()))) == fa
    assert "end_stop on actuator 0 at 0.261 s; first saturation x3bar_upper (0) at 0.006 s" == fa.describe()


# ---- in the harness, on the arm -----------------------------------------------------------------
class _Bang:
    """Full valve opening (``sign``) on the upper arm from step 20 on: the valve saturates first.

    ``sign = 1`` drives the upper arm into its end stop (0.3 s); ``-1`` retracts it, which swings
    the forearm so that one of its chambers cavitates (at 55 ms) before any stop.
    """

    def __init__(self, sign: float = 1.0):
        self.sign = sign

    def reset(self):
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.k += 1
        return np.array([self.sign if self.k > 20 else 0.0, 0.0], dtype=np.float32), state


def test_harness_reports_time_actuator_reason_and_first_saturation(tmp_path):
    res = evaluate({"bang": _Bang()}, ARM, [3], env_kwargs={"episode_length": 0.6}, workers=1, out=tmp_path)
    ep = res.episode("bang", 3)
    assert ep.status == "failed" and ep.termination_reason == "end_stop"
    fa = ep.failure
    assert fa is not None and fa.reason == "end_stop" and fa.actuator == 0
    assert fa.t == pytest.approx(ep.n_steps * 1e-3)
    assert fa.first_saturation is not None
    assert (fa.first_saturation.kind, fa.first_saturation.actuator) == ("valve", 0)
    assert fa.first_saturation.t == pytest.approx(0.021)
    # in the per-episode file, the summary JSON and summary.md
    files = res.save(tmp_path)
    one = json.loads((tmp_path / "episodes" / "bang" / "seed_3.json").read_text())
    assert one["result"]["failure"]["first_saturation"] == {"kind": "valve", "actuator": 0, "t": 0.021}
    summ = json.loads(files["json"].read_text())
    row = summ["summaries"]["bang"]["failures"][0]
    assert row["seed"] == 3 and row["feasible"] is True and row["failure"]["reason"] == "end_stop"
    assert summ["summaries"]["bang"]["headline"]["n_failed_feasible"] == 1
    md = files["markdown"].read_text()
    assert "### Failed episodes" in md and "| `bang` | 3 | yes | end_stop | 0 |" in md
    assert "| valve (0) | 0.021 |" in md
    assert ep.n_steps == 300
    assert "### Failure clusters" in md and "| end_stop | 0 | t < 0.5 s | valve (0) | 1 | 1 |" in md
    # resume reads the files back, analysis included
    again = evaluate({"bang": _Bang()}, ARM, [3], env_kwargs={"episode_length": 0.6}, workers=1, out=tmp_path,
                     resume=True)
    assert again.n_reused == 1 and again.episode("bang", 3) == ep


def test_controller_error_is_analysed_with_the_record_margin():
    res = evaluate({"f": FailingController(1, "raise", -1.0)}, "standin:ToyEHA-v0", [0], workers=1)
    ep = res.episodes[0]
    assert ep.status == "failed" and ep.failure is not None and ep.failure.reason == "controller_error"
    assert ep.failure.t == pytest.approx(5 * 0.01)


# ---- old result files ---------------------------------------------------------------------------
def test_result_files_without_the_analysis_still_load_and_summarize():
    old = [EpisodeResult.from_dict(json.loads((DATA / "results_v1" / f"{c}_seed_1092.json").read_text())
                                   ["result"]) for c in ("pi", "blf_dsc")]
    pi, blf = old
    assert pi.status == "ok" and pi.failure is None
    assert math.isnan(pi.actuators[0].z1_violation_fraction_start)
    assert blf.status == "failed" and blf.failure is None and blf.termination_reason == "end_stop"
    s = summarize_controller("blf_dsc", [blf], 2)
    assert s.failures[0][0] == 1092 and s.headline["n_failed_feasible"] == 1
    assert s.as_dict()["failures"][0]["failure"] is None
    clusters = failure_clusters([blf], 0.5)
    assert clusters[0]["reason"] == "end_stop" and clusters[0]["counts"] == {"blf_dsc": 1}
    assert summarize_controller("pi", [pi], 2).feasible.actuators[0]["rmse"].n == 1


# ---- violation shares over the start and the window ---------------------------------------------
def test_violation_fractions_start_and_window_hand_computed():
    dt = 0.1
    n = 8  # t = 0.1 .. 0.8; transient 0.35: start = 0.1, 0.2, 0.3; window = 0.4 .. 0.8
    z1 = np.full((n, 1), -1.0)
    z1[[0, 1, 5], 0] = 1.0
    cav = np.full((n, 1), -1.0)
    cav[[2, 6, 7], 0] = 1.0
    up = np.full((n, 1), -1.0)
    up[[0], 0] = 1.0
    lo = np.full((n, 1), -1.0)
    lo[[4], 0] = 1.0
    tr = M.EpisodeTrace(dt=dt, e=np.zeros((n, 1)), x3bar=np.zeros((n, 1)), u=np.zeros((n, 1)), v=np.ones(1),
                        z1=z1, x3bar_upper=up, x3bar_lower=lo, cavitation=cav)
    (m,) = M.actuator_metrics(tr, transient=0.35)
    assert m.z1_violation_fraction_start == pytest.approx(2 / 3)
    assert m.z1_violation_fraction == pytest.approx(1 / 5)
    assert m.x3bar_violation_fraction_start == pytest.approx(1 / 3)
    assert m.x3bar_violation_fraction == pytest.approx(1 / 5)
    assert m.cavitation_fraction_start == pytest.approx(1 / 3)
    assert m.cavitation_fraction == pytest.approx(2 / 5)
    (m0,) = M.actuator_metrics(tr, transient=0.0)
    assert math.isnan(m0.z1_violation_fraction_start) and m0.z1_violation_fraction == pytest.approx(3 / 8)


def test_headline_counts_failures_among_feasible_and_pools_the_finished():
    def ep(seed, status, feasible, rmse, z1):
        a = M.ActuatorMetrics(*([0.0] * 3), rmse, *([0.0] * 3), z1, 0.0, 0.0, 0.0)
        return EpisodeResult("c", seed, status, None if status == "ok" else "x", 10, False, 1.0, feasible,
                             (a, a) if status == "ok" else ())
    eps = [ep(0, "ok", True, 1e-3, 0.1), ep(1, "ok", True, 3e-3, 0.3), ep(2, "failed", True, 0, 0),
           ep(3, "failed", False, 0, 0), ep(4, "ok", False, 9.0, 0.9)]
    h = headline(eps)
    counts = (h["n_feasible"], h["n_failed_feasible"], h["n_finished_feasible"], h["n_failed_infeasible"])
    assert counts == (3, 1, 2, 1)
    assert h["failed_feasible_share"] == pytest.approx(1 / 3)
    assert h["rmse"] == pytest.approx(2e-3) and h["z1_violation_fraction"] == pytest.approx(0.2)


def test_cavitation_fails_by_default_and_is_a_violation_share_with_terminate_on_empty():
    kw = {"episode_length": 0.8}
    ep = evaluate({"bang": _Bang(-1.0)}, ARM, [3], workers=1, env_kwargs=kw).episodes[0]
    assert ep.status == "failed" and ep.failure.reason == "cavitation" and ep.failure.actuator == 1
    assert ep.failure.t == pytest.approx(0.055)
    assert (ep.failure.first_saturation.kind, ep.failure.first_saturation.actuator) == ("valve", 0)
    kw["terminate_on"] = []
    ep = evaluate({"bang": _Bang(-1.0)}, ARM, [3], workers=1, env_kwargs=kw).episodes[0]
    assert ep.status == "ok" and not ep.terminated and ep.failure is None
    m = ep.actuators[1]
    assert 0.5 < m.cavitation_fraction_start < 1.0 and m.cavitation_fraction > 0.5
    assert ep.actuators[0].cavitation_fraction == 0.0 == ep.actuators[0].cavitation_fraction_start
