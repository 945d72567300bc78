"""Residual RL: wrapper, zero residual = base, save/load, a short training run, seeds, benchmark table."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from _extras import require_extra

import ehagym  # noqa: F401
from agents.base import make_controller
from agents.residual.config import CONFIG_DIR, ConfigError, from_dict, load_config
from agents.residual.wrapper import ResidualWrapper, SeedSchedule
from ehagym.evaluation.seeds import check_disjoint

require_extra("rl")

ENV = "ehagym/HydraulicArm-v0"
KW = {"randomize": True, "episode_length": 0.2}


def tiny_config(tmp_path, **over):
    """A config that trains in a few seconds (tiny net, 0.2 s episodes = 20 decisions)."""
    cfg = load_config(CONFIG_DIR / "residual_pi_sac.yaml")
    d = cfg.to_dict()
    d["env"]["kwargs"] = dict(KW)
    d["policy"]["net_arch"] = [16]
    d["algo_kwargs"].update(buffer_size=2000, batch_size=32, learning_starts=40, gradient_steps=1)
    d["train"].update(total_timesteps=200, n_envs=2, eval_freq=100, eval_episodes=1, checkpoint_freq=100,
                      out=str(tmp_path / "run"), eval_seeds=[50_007, 50_008])
    for k, v in over.items():
        sec, key = k.split("__")
        d[sec][key] = v
    return from_dict(d)


def rollout_base(name, seed, n_steps):
    env = gym.make(ENV, **KW)
    obs, _ = env.reset(seed=seed)
    ctrl = make_controller(name, env, log_signals=False)
    us, es = [], []
    for _ in range(n_steps):
        u, _ = ctrl.predict(obs)
        obs, _, term, trunc, info = env.step(u)
        us.append(u.copy())
        es.append(info["e"].copy())
        if term or trunc:
            break
    return np.array(us), np.array(es)


@pytest.mark.parametrize("base", ["blf_dsc", "pi"])
def test_zero_residual_equals_base_bit_for_bit(base):
    us, es = rollout_base(base, 3, 200)
    env = ResidualWrapper(gym.make(ENV, **KW), base=base, scale=0.05)
    env.reset(seed=3)
    ua, ub, ee = [], [], []
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(2, np.float32))
        ua.append(info["u_applied"])
        ub.append(info["u_base"])
        ee.append(info["e"])
        done = term or trunc
    ua, ub = np.concatenate(ua), np.concatenate(ub)
    assert ua.shape == us.shape == (200, 2)
    assert np.array_equal(ua, ub)
    assert np.array_equal(ua, us)
    assert np.array_equal(ee[-1], es[-1])


def test_residual_moves_the_command_and_is_clipped():
    env = ResidualWrapper(gym.make(ENV, **KW), base="pi", scale=0.05)
    env.reset(seed=1)
    _, _, _, _, info = env.step(np.array([1.0, -1.0], np.float32))
    assert np.allclose(info["residual"], [[0.05, -0.05]] * env.n_hold)
    assert np.allclose(info["u_applied"], np.clip(info["u_base"] + info["residual"], -1, 1))
    assert set(info["reward_terms"]) == {"tracking", "residual", "rate", "tv", "termination"}
    assert info["residual_nonfinite"] is False and info["residual_nonfinite_count"] == 0
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="multiple"):
        ResidualWrapper(gym.make(ENV, **KW), policy_period=0.0105)


def test_wrapper_passes_sb3_env_checker():
    """SB3's checker accepts the wrapper without a single warning (warnings are errors here)."""
    from stable_baselines3.common.env_checker import check_env

    env = ResidualWrapper(gym.make(ENV, **KW), base="pi")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


def test_untrained_policy_is_zero_and_harness_matches_base(tmp_path):
    from agents.residual.train import build_model, make_vec_envs
    from ehagym.evaluation.runner import evaluate

    cfg = tiny_config(tmp_path)
    venv, eval_env = make_vec_envs(cfg, None)
    model = build_model(cfg, venv, None)
    obs = np.random.default_rng(0).normal(size=(5, venv.observation_space.shape[0])).astype(np.float32)
    a, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(a, np.zeros_like(a))
    run = tmp_path / "untrained"
    run.mkdir()
    model.save(run / "model.zip")
    venv.save(str(run / "vecnormalize.pkl"))
    cfg.dump(run / "config.yaml")
    res = evaluate(["pi", f"residual:{run}"], ENV, [11], env_kwargs=KW, workers=1, transient=0.05)
    e_pi, e_res = res.episode("pi", 11), res.episode(f"residual:{run}", 11)
    assert e_res.status == "ok"
    assert e_pi.actuators == e_res.actuators  # every metric identical


def test_train_save_load_resume(tmp_path):
    from stable_baselines3 import SAC

    from agents.residual.controller import load_residual_controller
    from agents.residual.train import train

    cfg = tiny_config(tmp_path)
    res = train(cfg)
    out = tmp_path / "run"
    assert res["num_timesteps"] == 200
    for name in ("model.zip", "vecnormalize.pkl", "config.yaml", "learning_curve.png", "train_info.json",
                 "best/best_model.zip", "best/vecnormalize.pkl", "eval/evaluations.npz",
                 "checkpoints/rl_model_100_steps.zip", "checkpoints/rl_model_vecnormalize_100_steps.pkl",
                 "checkpoints/rl_model_replay_buffer_100_steps.pkl"):
        assert (out / name).is_file(), name
    assert list((out / "tb").iterdir())
    assert load_config(out / "config.yaml").to_dict() == cfg.to_dict()

    # save/load: identical predictions
    model = SAC.load(out / "model.zip", device="cpu")
    again = SAC.load(out / "model.zip", device="cpu")
    obs = np.random.default_rng(1).normal(size=(8, model.observation_space.shape[0])).astype(np.float32)
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = again.predict(obs, deterministic=True)
    assert np.array_equal(a1, a2) and np.any(a1 != 0)

    # the harness controller applies exactly what the training wrapper applies for the same policy
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    env = gym.make(ENV, **KW)
    ctrl = load_residual_controller(out, env)
    venv = VecNormalize.load(str(out / "vecnormalize.pkl"),
                             DummyVecEnv([lambda: ResidualWrapper(gym.make(ENV, **KW), cfg.residual)]))
    venv.training = False
    wrapper = venv.venv.envs[0]
    feats, _ = wrapper.reset(seed=5)
    obs, _ = env.reset(seed=5)
    applied_w, applied_c, residual = [], [], []
    start = True
    for _ in range(5):
        a, _ = model.predict(venv.normalize_obs(feats[None]), deterministic=True)
        feats, _, _, _, info = wrapper.step(a[0])
        applied_w.append(info["u_applied"])
        residual.append(info["residual"])
        for _ in range(wrapper.n_hold):
            u, _ = ctrl.predict(obs, episode_start=np.array([start]))
            start = False
            applied_c.append(u)
            obs, *_ = env.step(u)
    assert np.array_equal(np.concatenate(applied_w), np.array(applied_c))
    assert np.any(np.concatenate(residual) != 0)  # the trained policy does act

    # resume from a checkpoint (CLI; the run's config.yaml is found beside it) continues the count
    from ehagym.cli import main

    ckpt = out / "checkpoints" / "rl_model_200_steps.zip"
    assert main(["train", "--resume", str(ckpt), "--set", "train.total_timesteps=300"]) == 0
    info = json.loads((out / "train_info.json").read_text())
    assert info["num_timesteps"] == 300 and info["resumed_from"] == str(ckpt)
    assert main(["train", "--config", str(out / "config.yaml"), "--set", "train.total_timestep=1"]) == 2


def test_seed_sets_must_be_disjoint(tmp_path):
    with pytest.raises(ConfigError, match="disjoint"):
        tiny_config(tmp_path, train__train_seeds={"range": [0, 100]}, train__eval_seeds=[5, 200])
    check_disjoint(a=range(0, 10), b=range(10, 20))
    with pytest.raises(ValueError, match="overlap"):
        check_disjoint(a=range(0, 10), b=range(9, 20))
    sched = SeedSchedule(range(1000, 1010), seed=3)
    assert all(1000 <= sched.next() < 1010 for _ in range(50))
    cyc = SeedSchedule([4, 5], cycle=True)
    assert [cyc.next() for _ in range(4)] == [4, 5, 4, 5]
    # the benchmark refuses seeds a committed model was trained on
    from agents.residual.benchmark import check_benchmark_seeds

    cfg = tiny_config(tmp_path)
    run = tmp_path / "m"
    run.mkdir()
    cfg.dump(run / "config.yaml")
    (run / "model.zip").write_bytes(b"")
    check_benchmark_seeds([str(run)], range(0, 5))
    with pytest.raises(ValueError, match="overlap"):
        check_benchmark_seeds([str(run)], [50_007])
    with pytest.raises(ValueError, match="overlap"):
        check_benchmark_seeds([str(run)], [100_000])


def test_config_errors_list_valid_keys(tmp_path):
    with pytest.raises(ConfigError, match="valid keys are .*total_timesteps"):
        load_config(CONFIG_DIR / "residual_sac.yaml", ["train.total_timestep=3"])
    with pytest.raises(ValueError, match="valid keys are .*scale"):
        load_config(CONFIG_DIR / "residual_sac.yaml", ["residual.scal=3"])
    with pytest.raises(ConfigError, match="valid sections"):
        load_config(CONFIG_DIR / "residual_sac.yaml", ["trian.seed=3"])
    from agents.residual.train import build_model, make_vec_envs

    cfg = tiny_config(tmp_path, algo_kwargs__learning_rat=1e-3)
    with pytest.raises(ConfigError, match="valid keys are .*learning_rate"):
        build_model(cfg, make_vec_envs(cfg, None)[0], None)
    for name in ("residual_sac", "residual_pi_sac", "pure_sac", "residual_ppo", "residual_td3"):
        load_config(CONFIG_DIR / f"{name}.yaml")


@pytest.mark.parametrize("algo", ["td3", "ppo"])
def test_other_algos_start_at_the_base(tmp_path, algo):
    from agents.residual.train import build_model, make_vec_envs

    extra = {"td3": {"learning_starts": 10, "batch_size": 16, "buffer_size": 500},
             "ppo": {"n_steps": 16, "batch_size": 16, "n_epochs": 1}}[algo]
    d = tiny_config(tmp_path).to_dict()
    d["algo"], d["algo_kwargs"] = algo, {"gamma": 0.98, **extra}
    cfg = from_dict(d)
    venv, _ = make_vec_envs(cfg, None)
    model = build_model(cfg, venv, None)
    obs = np.random.default_rng(0).normal(size=(4, venv.observation_space.shape[0])).astype(np.float32)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], np.zeros((4, 2), np.float32))
    model.learn(64)
    assert model.num_timesteps >= 64


def test_benchmark_table_shape(tmp_path):
    from agents.residual.benchmark import PAIRED_METRICS, paired_markdown, paired_table
    from ehagym.evaluation.runner import evaluate

    res = evaluate({"a": "pi", "b": "blf_dsc"}, ENV, [1, 2, 3], env_kwargs=KW, workers=1, transient=0.05)
    rows = paired_table(res, [("b", "a")])
    assert len(rows) == 2 * len(PAIRED_METRICS)
    assert {(r["actuator"], r["metric"]) for r in rows} == {(i, m) for i in (0, 1) for m in PAIRED_METRICS}
    for r in rows:
        assert r["n"] == 3 and r["ci_low"] <= r["diff_mean"] <= r["ci_high"]
        assert r["diff_mean"] == pytest.approx(r["candidate_mean"] - r["reference_mean"])
        assert 0 <= r["n_lower"] <= r["n"]
    rmse = [r for r in rows if r["metric"] == "rmse"]
    # BLF-DSC beats PI on both joints, on every seed
    assert all(r["diff_mean"] < 0 and r["significant"] and r["n_lower"] == 3 for r in rmse)
    md = paired_markdown(rows)
    assert md.count("\n| b | a |") == len(rows)
    with pytest.raises(ValueError, match="not in the result"):
        paired_table(res, [("c", "a")])


def test_residual_modules_import_without_torch():
    code = ("import sys, ehagym, agents.residual, agents.residual.core, agents.residual.wrapper, "
            "agents.residual.config, agents.residual.benchmark, agents.residual.controller; "
            "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_committed_pi_residual_loads_and_beats_pi():
    from pathlib import Path

    from ehagym.evaluation.runner import evaluate

    path = Path(__file__).resolve().parents[1] / "models" / "residual_pi_sac"
    assert (path / "model.zip").is_file(), f"{path} is committed with the repository"
    label = f"residual:{path}"
    res = evaluate(["pi", label], ENV, [0], env_kwargs={"randomize": True, "episode_length": 1.5}, workers=1)
    pi, rl = res.episode("pi", 0), res.episode(label, 0)
    assert rl.status == "ok"
    assert rl.actuators[0].rmse < pi.actuators[0].rmse  # measured on 91/91 held-out seeds (docs/rl.md)


def test_seed_fixes_the_run(tmp_path):
    from stable_baselines3 import SAC

    from agents.residual.train import train

    preds = []
    for name in ("a", "b"):
        cfg = tiny_config(tmp_path, train__total_timesteps=120, train__out=str(tmp_path / name))
        train(cfg)
        model = SAC.load(tmp_path / name / "model.zip", device="cpu")
        obs = np.random.default_rng(2).normal(size=(6, model.observation_space.shape[0])).astype(np.float32)
        preds.append(model.predict(obs, deterministic=True)[0])
    assert np.array_equal(preds[0], preds[1]) and np.any(preds[0] != 0)
