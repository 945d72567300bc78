"""The bench residual setting: base configs named by file, the TV(u) reward term, seed registry."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from ehagym.configs import ROOT

import ehagym  # noqa: F401 - registers the ids
from agents.base import make_controller
from agents.residual.config import CONFIG_DIR, from_dict, load_config
from agents.residual.wrapper import ResidualSettings, ResidualWrapper, resolve_base_config
from ehagym.spec import SpecError

ENV = "ehagym/HydraulicArm-v0"
BENCH = {"randomize": "paper_bounds", "sensors": "bench"}
TUNED_PI = "controllers/tuned/bench/pi.yaml"


# ---- residual.base_config as a file --------------------------------------------------------------
def test_shipped_base_config_resolves_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no repository below: only the package's configs can be found
    res, data = resolve_base_config(TUNED_PI, "pi")
    want = yaml.safe_load((ROOT / "controllers" / "tuned" / "bench" / "pi.yaml").read_text("utf-8"))
    assert res.is_file() and "controller" not in data
    assert data == {k: v for k, v in want.items() if k != "controller"}
    s = ResidualSettings.from_dict({"base": "pi", "base_config": TUNED_PI})
    assert s.base_config_mapping() == data


def test_base_config_file_drives_the_base_controller(tmp_path):
    env = gym.make(ENV, episode_length=0.05, **BENCH)
    w = ResidualWrapper(env, base="pi", base_config=TUNED_PI)
    obs, info = w.reset(seed=3)
    data = resolve_base_config(TUNED_PI, "pi")[1]
    tuned = make_controller("pi", gym.make(ENV, episode_length=0.05, **BENCH), config=data)
    default = make_controller("pi", gym.make(ENV, episode_length=0.05, **BENCH))
    o, _ = w.env.unwrapped.reset(seed=3)
    u_tuned = np.asarray(tuned.predict(o)[0], np.float32)
    u_default = np.asarray(default.predict(o)[0], np.float32)
    assert np.array_equal(info["u_base"], u_tuned) and not np.array_equal(u_tuned, u_default)
    # a filesystem path gives the same controller
    f = tmp_path / "mine.yaml"
    f.write_text(yaml.safe_dump({"controller": "pi", **data}), encoding="utf-8")
    w2 = ResidualWrapper(gym.make(ENV, episode_length=0.05, **BENCH), base="pi", base_config=str(f))
    assert np.array_equal(w2.reset(seed=3)[1]["u_base"], info["u_base"])


def test_base_config_errors_name_the_field(tmp_path):
    with pytest.raises(SpecError, match="controller 'pi', but residual.base is 'blf_dsc'"):
        ResidualSettings.from_dict({"base": "blf_dsc", "base_config": TUNED_PI})
    with pytest.raises(SpecError, match="neither a config shipped with ehagym"):
        ResidualSettings.from_dict({"base": "pi", "base_config": "controllers/tuned/bench/nope.yaml"})
    f = tmp_path / "nokey.yaml"
    f.write_text("k_p: 50.0\n", encoding="utf-8")
    with pytest.raises(SpecError, match="controller None"):
        ResidualSettings.from_dict({"base": "pi", "base_config": str(f)})
    with pytest.raises(SpecError, match="needs a base controller"):
        ResidualSettings.from_dict({"base": None, "base_config": TUNED_PI})


@pytest.mark.parametrize("name", ["residual_blf_dsc_sac", "residual_blf_dsc_ppo", "residual_blf_dsc_td3",
                                  "residual_pi_sac"])
def test_bench_configs_are_the_bench_setting(name):
    cfg = load_config(CONFIG_DIR / "bench" / f"{name}.yaml")
    assert cfg.env == {"id": ENV, "kwargs": {**BENCH, "episode_length": 3.0}}
    assert cfg.residual.base_config == f"controllers/tuned/bench/{cfg.residual.base}.yaml"
    assert cfg.residual.tv_weight > 0 and cfg.train.batched
    assert cfg.residual.base_config_mapping() == resolve_base_config(cfg.residual.base_config,
                                                                     cfg.residual.base)[1]
    again = from_dict(yaml.safe_load(yaml.safe_dump(cfg.to_dict())))  # what config.yaml of a run holds
    assert again.residual == cfg.residual


# ---- the TV(u) term ------------------------------------------------------------------------------
def _episode(tv_weight, actions, seed=4, length=0.25):
    env = ResidualWrapper(gym.make(ENV, episode_length=length, **BENCH), base="pi", scale=0.2,
                          base_config=TUNED_PI, tv_weight=tv_weight)
    env.reset(seed=seed)
    out = []
    for a in actions:
        _, r, term, trunc, info = env.step(a)
        out.append((r, info))
        if term or trunc:
            break
    return env, out


def test_tv_term_is_the_applied_commands_total_variation_in_volts_per_second():
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (40, 2)).astype(np.float32)
    w = 0.02
    env, steps = _episode(w, acts)
    u_max = np.array([p.u_max for p in env.unwrapped.nominal_actuator_params])
    dt = env.unwrapped.dt
    prev = None
    for r, info in steps:
        u = info["u_applied"].astype(np.float64)
        jumps = [abs(u[k] - (u[k - 1] if k else (u[0] if prev is None else prev))) for k in range(len(u))]
        tv_volts_per_s = sum(jumps) * u_max / (len(u) * dt)  # the episode's first step counts no jump
        assert info["reward_terms"]["tv"] == pytest.approx(-w * tv_volts_per_s.mean(), rel=1e-12, abs=0)
        assert r == pytest.approx(sum(info["reward_terms"].values()), rel=1e-12)
        prev = u[-1]
    # over the episode, the terms add up to the total variation of all applied commands [V]
    u_all = np.vstack([info["u_applied"] for _, info in steps]).astype(np.float64)
    total = sum(-info["reward_terms"]["tv"] / w * env.n_hold * dt for _, info in steps)
    volts = sum(abs(u_all[k] - u_all[k - 1]) for k in range(1, len(u_all))) * u_max
    assert total == pytest.approx(volts.mean(), rel=1e-10)
    assert total > 0


def test_removing_the_tv_penalty_changes_the_reward_by_the_term():
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (25, 2)).astype(np.float32)
    _, with_tv = _episode(0.02, acts)
    _, without = _episode(0.0, acts)
    assert len(with_tv) == len(without)
    diffs = []
    for (r1, i1), (r0, i0) in zip(with_tv, without, strict=True):
        assert np.array_equal(i1["u_applied"], i0["u_applied"])  # same commands: the reward differs only
        assert i0["reward_terms"]["tv"] == 0.0
        assert r1 - r0 == pytest.approx(i1["reward_terms"]["tv"], rel=1e-9, abs=1e-12)
        diffs.append(r1 - r0)
    assert max(diffs) < 0 and min(diffs) < -1e-3  # the penalty is felt: a missing term fails here


def test_default_tv_weight_keeps_old_rewards():
    old = load_config(CONFIG_DIR / "residual_pi_sac.yaml")
    assert old.residual.tv_weight == 0.0
    _, steps = _episode(0.0, np.full((3, 2), 0.7, np.float32))
    for r, info in steps:
        t = info["reward_terms"]
        assert r == t["tracking"] + t["residual"] + t["rate"] + t["termination"]


# ---- seeds ----------------------------------------------------------------------------------------
def test_training_and_validation_seeds_stay_out_of_the_evaluation_registry():
    from agents.residual.train import check_registry_disjoint
    from ehagym.evaluation.seeds import EVALUATION_SEEDS

    assert EVALUATION_SEEDS["rl_paired_bench"] == range(8000, 8100)
    for name in ("residual_blf_dsc_sac", "residual_pi_sac"):
        t = load_config(CONFIG_DIR / "bench" / f"{name}.yaml").train
        check_registry_disjoint(t.train_seed_set, t.eval_seed_list)
        assert set(t.eval_seed_list) <= set(EVALUATION_SEEDS["rl_validation"])
    with pytest.raises(ValueError, match="training seeds and evaluation seeds 'rl_paired_bench' overlap"):
        check_registry_disjoint(range(7990, 8010))
    with pytest.raises(ValueError, match="validation seeds and evaluation seeds 'judging_round' overlap"):
        check_registry_disjoint(range(100_000, 100_010), [6000])
    with pytest.raises(ValueError, match="training seeds and evaluation seeds 'rl_validation' overlap"):
        check_registry_disjoint(range(50_000, 50_010))


# ---- the committed bench models -----------------------------------------------------------------
BENCH_MODELS = ("residual_pi_sac_bench", "residual_blf_dsc_sac_bench", "residual_blf_dsc_td3_bench",
                "residual_blf_dsc_ppo_bench")


@pytest.mark.parametrize("name", BENCH_MODELS)
def test_bench_model_loads_in_the_harness(name):
    from _extras import require_extra

    require_extra("rl")
    from agents.residual.controller import config_of, model_files
    from ehagym.evaluation.runner import evaluate

    root = Path(__file__).resolve().parents[1]
    path = root / "models" / name
    files = ("config.yaml", "model.zip", "vecnormalize.pkl", "learning_curve.png", "train_info.json",
             "README.md")
    for f in files:
        assert (path / f).is_file(), f
        assert (path / f).stat().st_size < 4_000_000, f
    cfg = config_of(path)
    assert cfg.env["kwargs"] == {**BENCH, "episode_length": 3.0}
    assert cfg.residual.base_config == f"controllers/tuned/bench/{cfg.residual.base}.yaml"
    assert any(str(f).endswith(cfg.residual.base_config) for f in model_files(path))
    info = json.loads((path / "train_info.json").read_text(encoding="utf-8"))
    assert info["num_timesteps"] >= (300_000 if cfg.algo == "ppo" else 100_000)
    assert info["wall_time_s"] > 0 and info["env_steps"] == info["num_timesteps"] * 10
    spec = f"residual:{path}"
    res = evaluate([spec], ENV, [8000], env_kwargs={**BENCH, "episode_length": 0.1}, transient=0.02,
                   workers=1)
    ep = res.episodes[0]
    assert ep.status == "ok", ep.reason
    assert ep.controller_counts == {"residual_nonfinite": 0}


def test_paired_bench_runs_the_shipped_bench_configs_and_says_why_the_others_are_left_out():
    root = Path(__file__).resolve().parents[1]
    pb = json.loads((root / "models" / "benchmark" / "paired_bench.json").read_text(encoding="utf-8"))
    verdict = json.loads((root / "docs" / "results" / "verdicts" / "bench.json").read_text(encoding="utf-8"))
    shipped = {p.stem for p in (ROOT / "controllers" / "tuned" / "bench").glob("*.yaml")}
    assert set(pb["base_configs"]) == shipped
    assert {b for _, b in pb["pairs"]} <= shipped
    assert set(pb["summary"]) == shipped | {c for c, _ in pb["pairs"]}
    assert set(pb["left_out"]) == set(verdict["controllers"]) - shipped
    for name, x in pb["left_out"].items():
        assert x["not_promoted"] == verdict["controllers"][name]["not_promoted"]
