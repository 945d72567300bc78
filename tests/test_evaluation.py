"""Tests of ehagym.evaluation: metrics on hand-computed signals, fairness, determinism, failures, resume."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
import standin  # noqa: F401  (registers standin:ToyEHA-v0)
from _extras import require_extra
from standin import FailingController, PController

from ehagym.evaluation import metrics as M
from ehagym.evaluation.runner import EpisodeResult, evaluate
from ehagym.evaluation.stats import summarize_values

TOY = "standin:ToyEHA-v0"
TESTS_DIR = str(Path(__file__).resolve().parent)


# ---- metrics on hand-computed signals -----------------------------------------------------------


def _trace():
    dt = 0.1
    # 6 steps, t = 0.1 ... 0.6; transient 0.25 keeps steps 3..6 (t = 0.3, 0.4, 0.5, 0.6)
    e = np.array([[9.0, 0.0], [9.0, 0.0], [1.0, 2.0], [-1.0, 2.0], [3.0, -2.0], [1.0, 2.0]]) * 1e-3
    x3 = np.array([[99, 0], [99, 0], [10, -5], [20, -8], [-4, 1], [6, 2]], dtype=float) * 1e5
    u = np.array([[9, 9], [9, 9], [1, 0], [2, 0], [-2, 1], [0, 1]], dtype=float)
    z1 = np.abs(e) - 1.5e-3
    upper = x3 - 15e5
    lower = -5e5 - x3
    return M.EpisodeTrace(dt=dt, e=e, x3bar=x3, u=u, v=np.array([0.5, 0.625]), z1=z1,
                          x3bar_upper=upper, x3bar_lower=lower,
                          feasibility_margin=np.array([0.3] * 5 + [-0.1]))


def test_metrics_hand_computed():
    a0, a1 = M.actuator_metrics(_trace(), transient=0.25)
    w0 = np.array([1.0, -1.0, 3.0, 1.0]) * 1e-3
    assert a0.e_max == pytest.approx(3e-3)
    assert a0.mu_e == pytest.approx(1e-3)
    # sample std: deviations 0, -2, 2, 0 mm -> sqrt(8/3) mm
    assert a0.sigma_e == pytest.approx(math.sqrt(8.0 / 3.0) * 1e-3)
    assert a0.rmse == pytest.approx(math.sqrt(np.mean(w0**2)))
    assert a0.rmse == pytest.approx(math.sqrt(12.0 / 4.0) * 1e-3)
    assert a0.x3bar_max == pytest.approx(20e5)
    assert a0.x3bar_min == pytest.approx(-4e5)
    assert a0.x3bar_prime_min == pytest.approx(-20e5 / 0.5)
    assert a1.x3bar_prime_min == pytest.approx(-2e5 / 0.625)
    # |z1| >= 1.5 mm: actuator 0 at 3 mm only (1 of 4); actuator 1 always (2 mm)
    assert a0.z1_violation_fraction == pytest.approx(0.25)
    assert a1.z1_violation_fraction == pytest.approx(1.0)
    # x3bar outside [-5, 15] bar: actuator 0 at 20 bar (1 of 4); actuator 1 at -8 bar (1 of 4)
    assert a0.x3bar_violation_fraction == pytest.approx(0.25)
    assert a1.x3bar_violation_fraction == pytest.approx(0.25)
    assert a0.u_rms == pytest.approx(math.sqrt((1 + 4 + 4 + 0) / 4.0))
    # total variation |2-1| + |-2-2| + |0+2| = 7 V over a window of 4 * 0.1 s
    assert a0.u_total_variation == pytest.approx(7.0 / 0.4)
    assert a1.u_total_variation == pytest.approx(1.0 / 0.4)
    assert M.episode_feasibility_margin(_trace()) == pytest.approx(-0.1)


def test_x3bar_prime_identity_matches_table2():
    # Table II: x3bar'_min = -x3bar_max / v with v = A_b / A_a = 1.25 / 2.01 (PI upper arm row)
    v = 1.25 / 2.01
    tr = M.EpisodeTrace(dt=1.0, e=np.zeros((3, 1)), x3bar=np.array([[41.92e5], [0.0], [-3e5]]),
                        u=np.zeros((3, 1)), v=np.array([v]))
    m = M.actuator_metrics(tr, transient=0.0)[0]
    assert m.x3bar_prime_min * 1e-5 == pytest.approx(-67.40, abs=0.01)


def test_window_errors_and_t_end():
    tr = _trace()
    with pytest.raises(ValueError, match="window"):
        M.actuator_metrics(tr, transient=0.55)
    a0 = M.actuator_metrics(tr, transient=0.25, t_end=0.4)[0]
    assert a0.e_max == pytest.approx(1e-3)
    assert a0.mu_e == pytest.approx(0.0)


def test_summarize_values_directions_and_bootstrap():
    x = [3.0, -7.0, 1.0, 5.0]
    assert summarize_values(x, "max").worst == 5.0
    assert summarize_values(x, "min").worst == -7.0
    assert summarize_values(x, "absmax").worst == -7.0
    s = summarize_values(x, "max", seed=3)
    assert s.mean == pytest.approx(0.5)
    assert s.std == pytest.approx(np.std(x, ddof=1))
    assert s.median == pytest.approx(2.0)
    assert s.ci_low < s.mean < s.ci_high
    assert s == summarize_values(x, "max", seed=3)  # seeded: reproducible
    assert s.ci_low != summarize_values(x, "max", seed=4).ci_low or s.ci_high != summarize_values(
        x, "max", seed=4).ci_high
    one = summarize_values([2.0, float("nan")], "max")
    assert (one.n, one.std, one.ci_low, one.ci_high) == (1, 0.0, 2.0, 2.0)
    assert summarize_values([], "max").n == 0
    # a wide sample has a wide interval around its mean
    rng = np.random.default_rng(0)
    big = rng.normal(10.0, 2.0, 400)
    sb = summarize_values(big.tolist(), "max")
    assert sb.ci_low < 10.0 < sb.ci_high and sb.ci_high - sb.ci_low < 1.0


def test_unknown_metric():
    with pytest.raises(ValueError, match="valid metrics are"):
        M.check_metric_names(["e_max", "bogus"])


# ---- runner: fairness, infeasibility, failures ---------------------------------------------------


def test_same_episode_for_every_controller_and_seed():
    res = evaluate({"a": PController(1, 100.0), "b": PController(1, 300.0), "pi": "pi"}, TOY, [0, 1],
                   env_kwargs={"episode_length": 0.3}, transient=0.05, workers=1, record=True)
    for s in (0, 1):
        yd = [res.traces[(c, s)][0].y_d for c in ("a", "b", "pi")]
        assert np.array_equal(yd[0], yd[1]) and np.array_equal(yd[0], yd[2])
    assert not np.array_equal(res.traces[("a", 0)][0].y_d, res.traces[("a", 1)][0].y_d)
    assert res.episode("a", 0) != res.episode("b", 0)
    # the log of a named controller comes back, shaped (T, n_actuators)
    assert res.traces[("pi", 0)][1]["z1"].shape == (30, 1)


def test_infeasible_reported_apart():
    seeds = list(range(8))
    res = evaluate([PController(1)], TOY, seeds, env_kwargs={"episode_length": 0.3}, transient=0.05,
                   workers=1)
    s = res.summaries["PController"]
    eps = res.episodes
    infeas = [e for e in eps if not e.feasible]
    assert 0 < len(infeas) < len(eps), "the stand-in draws both feasible and infeasible episodes"
    assert s.n_infeasible == len(infeas)
    assert s.feasible.n_episodes == len(eps) - len(infeas)
    assert s.infeasible.n_episodes == len(infeas)
    feas_emax = [e.actuators[0].e_max for e in eps if e.feasible]
    assert s.feasible.actuators[0]["e_max"].mean == pytest.approx(np.mean(feas_emax))
    assert s.feasible.episode["feasibility_margin"].worst >= 0.0
    assert s.infeasible.episode["feasibility_margin"].worst < 0.0


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_failing_controller_marks_episode_and_run_completes(mode):
    seeds = list(range(6))
    res = evaluate({"bad": FailingController(1, mode=mode), "good": PController(1)}, TOY, seeds,
                   env_kwargs={"episode_length": 0.3}, transient=0.05, workers=1)
    bad = [res.episode("bad", s) for s in seeds]
    failed = [e for e in bad if e.status == "failed"]
    assert 0 < len(failed) < len(seeds)
    for e in failed:
        assert ("boom" in e.reason) if mode == "raise" else ("non-finite action" in e.reason)
        assert e.actuators == ()
    assert all(res.episode("good", s).status == "ok" for s in seeds)
    assert res.summaries["bad"].n_failed == len(failed)
    assert res.summaries["bad"].n_ok + res.summaries["bad"].n_failed == len(seeds)
    assert "Failed episodes" in res.to_markdown()


def test_overrides_change_results():
    base = evaluate(["pi"], TOY, [0, 1], env_kwargs={"episode_length": 0.3}, transient=0.05, workers=1)
    kp = evaluate(["pi"], TOY, [0, 1], env_kwargs={"episode_length": 0.3}, transient=0.05, workers=1,
                  controller_configs={"pi": {"k_p": 400.0}})
    env = evaluate(["pi"], TOY, [0, 1], env_kwargs={"episode_length": 0.3, "gain_spread": 0.0},
                   transient=0.05, workers=1)
    e0 = base.episode("pi", 0).actuators[0].e_max
    assert kp.episode("pi", 0).actuators[0].e_max < e0  # stiffer loop: smaller error
    assert env.episode("pi", 0).actuators[0].e_max != e0
    assert kp.controller_configs == {"pi": {"k_p": 400.0}}


def test_bad_inputs_list_valid_choices():
    with pytest.raises(ValueError, match="registered controllers are .*'pi'"):
        evaluate(["pid"], TOY, [0])
    with pytest.raises(ValueError, match="valid ids are"):
        evaluate(["pi"], "ehagym/NoSuchEnv-v0", [0])
    with pytest.raises(ValueError, match="valid options are .*episode_length"):
        evaluate(["pi"], TOY, [0], env_kwargs={"episode_len": 1.0})
    with pytest.raises(ValueError, match="valid keys are .*k_p"):
        evaluate(["pi"], TOY, [0], controller_configs={"pi": {"kp": 1.0}})
    with pytest.raises(ValueError, match="valid backends"):
        evaluate(["pi"], TOY, [0], backend="dask")
    with pytest.raises(ValueError, match="not evaluated"):
        evaluate(["pi"], TOY, [0], controller_configs={"qlf_dob": {"k1": 1.0}})
    with pytest.raises(ValueError, match="duplicate"):
        evaluate(["pi", "pi"], TOY, [0])


def test_model_specs_are_clear_errors(tmp_path):
    from ehagym.evaluation.runner import resolve_controllers

    # a bare path is no spec: the error lists the registered names and schemes
    listed = r"registered controllers are .*'pi'.*scheme in \['config', 'residual', 'sb3'\]"
    with pytest.raises(ValueError, match=listed):
        resolve_controllers([str(tmp_path / "policy.zip")])
    (entry,) = resolve_controllers([f"sb3:{tmp_path / 'policy.zip'}"])
    assert entry.kind == "spec" and entry.label == f"sb3:{tmp_path / 'policy.zip'}"
    # a missing model file is named before any episode runs (SB3 is not imported for that)
    with pytest.raises(FileNotFoundError, match="policy.zip"):
        evaluate([f"sb3:{tmp_path / 'policy.zip'}"], TOY, [0], env_kwargs={"episode_length": 0.2},
                 transient=0.05, workers=1)
    with pytest.raises(FileNotFoundError, match="no model.zip"):
        evaluate([f"residual:{tmp_path}"], TOY, [0], workers=1)


# ---- determinism across worker counts and backends -----------------------------------------------


def _comparable(res):
    return [e.to_dict() | {"wall_time_s": 0.0} for e in res.episodes], {k: s.as_dict() for k, s in
                                                                        res.summaries.items()}


@pytest.fixture(scope="module")
def reference_run():
    return evaluate({"p": PController(2), "pi": "pi"}, TOY, range(5),
                    env_kwargs={"episode_length": 0.4, "n_actuators": 2}, transient=0.05, workers=1)


def test_identical_with_two_workers(reference_run):
    res2 = evaluate({"p": PController(2), "pi": "pi"}, TOY, range(5),
                    env_kwargs={"episode_length": 0.4, "n_actuators": 2}, transient=0.05, workers=2)
    assert res2.episodes == reference_run.episodes
    assert _comparable(res2) == _comparable(reference_run)
    assert res2.n_actuators == 2 and len(res2.episodes[0].actuators) == 2


EHA = "ehagym/EHA-v0"
EHA_KW = {"episode_length": 0.3, "randomize": True}


def _real_controllers():
    return ["pi", "blf_dsc"]


@pytest.fixture(scope="module")
def eha_reference():
    return evaluate(_real_controllers(), EHA, [0, 1], env_kwargs=EHA_KW, transient=0.1, workers=1)


def test_real_env_identical_with_two_workers(eha_reference):
    res = evaluate(_real_controllers(), EHA, [0, 1], env_kwargs=EHA_KW, transient=0.1, workers=2)
    assert res.episodes == eha_reference.episodes
    assert all(e.status == "ok" for e in res.episodes), [e.reason for e in res.episodes]
    # same seed, different controllers -> same plant draw (same feasibility margin)
    for s in (0, 1):
        assert len({res.episode(c, s).feasibility_margin for c in res.controllers}) == 1


def test_identical_on_ray(reference_run, eha_reference):
    """One local Ray instance for both checks (Ray starts slowly)."""
    require_extra("ray")
    import ray
    env = {"PYTHONPATH": os.pathsep.join([TESTS_DIR, os.environ.get("PYTHONPATH", "")])}
    try:
        res = evaluate({"p": PController(2), "pi": "pi"}, TOY, range(5),
                       env_kwargs={"episode_length": 0.4, "n_actuators": 2}, transient=0.05,
                       backend="ray", ray_init_kwargs={"num_cpus": 2, "runtime_env": {"env_vars": env}})
        real = evaluate(_real_controllers(), EHA, [0, 1], env_kwargs=EHA_KW, transient=0.1, backend="ray")
    finally:
        ray.shutdown()
    assert res.episodes == reference_run.episodes
    assert _comparable(res) == _comparable(reference_run)
    assert real.episodes == eha_reference.episodes
    assert _comparable(real) == _comparable(eha_reference)


# ---- files and resume -----------------------------------------------------------------------------


def test_results_written_and_resume_recomputes_only_missing(tmp_path):
    out = tmp_path / "run"
    seen = []

    class Crash(Exception):
        pass

    def crash_after_three(r):
        seen.append(r)
        if len(seen) == 3:
            raise Crash

    kw = dict(env_kwargs={"episode_length": 0.3}, transient=0.05, workers=1, out=out)
    with pytest.raises(Crash):
        evaluate(["pi"], TOY, range(6), on_episode=crash_after_three, **kw)
    assert not (out / "episodes").exists()  # a failed run replaces no result ...
    files = sorted((out / ".staging" / "episodes" / "pi").glob("seed_*.json"))  # ... and keeps its episodes
    assert len(files) == 3
    assert not list(out.rglob(".*.tmp*")), "no temporary file left behind"
    stamps = {f.name: f.stat().st_mtime_ns for f in files}
    res = evaluate(["pi"], TOY, range(6), resume=True, **kw)
    assert (res.n_reused, res.n_computed) == (3, 3)
    assert {f.name: (out / "episodes" / "pi" / f.name).stat().st_mtime_ns for f in files} == stamps
    assert not (out / ".staging").exists()
    full = evaluate(["pi"], TOY, range(6), env_kwargs={"episode_length": 0.3}, transient=0.05, workers=1)
    assert res.episodes == full.episodes
    # a different configuration does not reuse the files
    res2 = evaluate(["pi"], TOY, range(6), resume=True, controller_configs={"pi": {"k_p": 50.0}}, **kw)
    assert res2.n_reused == 0
    # saved outputs: strict JSON, CSV, Markdown
    files = res.save(out)
    data = json.loads(files["json"].read_text())
    assert data["controllers"] == ["pi"] and len(data["episodes"]) == 6
    assert EpisodeResult.from_dict(data["episodes"][0]) == res.episodes[0]
    assert files["episodes_csv"].read_text().count("\n") == 7
    assert "| pi |" in files["markdown"].read_text()


# ---- reproduce: file shapes (stand-in env; the real arm is checked in test_reproduce_arm) ---------


def test_reproduce_writes_table2_shape(tmp_path):
    from ehagym.evaluation import reproduce as R

    out = R.reproduce(tmp_path, controllers=["pi"], env_id=TOY, workers=1, transient=0.05,
                      base_env_kwargs={"n_actuators": 2, "episode_length": 0.3, "randomize": False})
    doc = json.loads((tmp_path / "table2.json").read_text())
    assert set(doc["setting"]) == {"ideal", "encoder8bit"}
    for setting in ("ideal", "encoder8bit"):
        arms = doc["setting"][setting]["pi"]
        assert set(arms) == {"upper", "fore"}
        for arm in arms.values():
            assert set(arm) == set(R.TABLE2_KEYS)
            assert arm["x3bar_prime_min_bar"] < 0 < arm["e_max_mm"]
    # the sensor setting reaches the env: quantized measurements change the result
    assert doc["setting"]["ideal"]["pi"]["upper"] != doc["setting"]["encoder8bit"]["pi"]["upper"]
    md = (tmp_path / "table2.md").read_text()
    assert "paper PI" in md and "| upper | e_max_mm |" in md and "3.690" in md
    assert (tmp_path / "figures" / "ideal" / "fig5_tracking_errors.png").stat().st_size > 0
    assert out["table2"] == tmp_path / "table2.json"
    with pytest.raises(ValueError, match="valid settings"):
        R.reproduce(tmp_path, settings=["bench9"], env_id=TOY)


def test_reproduce_arm_table2_shape_and_figures(tmp_path):
    """The real HydraulicArm-v0 with every controller, on a short episode (full run: make reproduce)."""
    from ehagym.evaluation import reproduce as R

    out = R.reproduce(tmp_path, workers=1, transient=0.1, env_overrides={"episode_length": 0.35},
                      figures=["ideal"])
    doc = json.loads(out["table2"].read_text())
    assert list(doc["setting"]) == ["ideal", "encoder8bit"]
    for setting, tab in doc["setting"].items():
        assert list(tab) == list(R.CONTROLLERS) + list(R.SETTING_EXTRA_CONTROLLERS.get(setting, ()))
        for arms in tab.values():
            assert list(arms) == ["upper", "fore"]
            for arm in arms.values():
                assert set(R.TABLE2_KEYS) <= set(arm)
                if "failed" not in arm:
                    assert arm["e_max_mm"] >= abs(arm["mu_e_mm"])
                    assert arm["x3bar_prime_min_bar"] == pytest.approx(-arm["x3bar_max_bar"] / (1.25 / 2.01))
    assert "failed" not in doc["setting"]["ideal"]["pi"]["upper"]
    assert doc["meta"]["payload"] == 1.0
    figs = {p.name for p in (tmp_path / "figures" / "ideal").glob("*.png")}
    assert not (tmp_path / "figures" / "encoder8bit").exists()
    for name in ("fig5_tracking_errors.png", "fig6_load_pressures.png", "fig7_surface_errors_blf_dsc.png",
                 "fig8_alpha_dot_qlf_dob.png", "fig9_disturbance.png",
                 "fig10_parameter_estimates_blf_dsc.png"):
        assert name in figs


@pytest.mark.slow  # imports torch (seconds on a loaded machine)
def test_sb3_model_zip_is_evaluated(tmp_path):
    require_extra("rl")
    import gymnasium as gym
    import stable_baselines3 as sb3

    env = gym.make(TOY, episode_length=0.2)
    model = sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, policy_kwargs={"net_arch": [8]}, seed=0,
                    device="cpu")
    path = tmp_path / "ppo_toy.zip"
    model.save(path)
    res = evaluate({"ppo_toy": f"sb3:{path}", "pi": "pi"}, TOY, [0, 1], env_kwargs={"episode_length": 0.2},
                   transient=0.05, workers=1)
    assert res.controllers == ["ppo_toy", "pi"]
    assert all(e.status == "ok" for e in res.episodes), [e.reason for e in res.episodes]
    # the algorithm is read from the zip; naming it explicitly gives the same result
    named = evaluate({"ppo_toy": f"sb3:PPO:{path}"}, TOY, [0, 1], env_kwargs={"episode_length": 0.2},
                     transient=0.05, workers=1)
    assert named.episodes == res.episodes[:2]
