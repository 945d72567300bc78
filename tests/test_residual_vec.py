"""The residual VecEnv on the batched physics: equal to a DummyVecEnv of single residual envs, SB3 use."""

from __future__ import annotations

import numpy as np
import pytest
from _extras import require_extra

require_extra("rl")

from agents.residual.vec import make_vec_env  # noqa: E402

ENV = "ehagym/HydraulicArm-v0"
# 0.205 s = 205 env steps: every truncation falls at the 6th env step of a 10-step hold
KW = {"randomize": True, "episode_length": 0.205}


def same(a, b, where="info"):
    """Deep equality, bit for bit for floats and arrays (dtype and shape included)."""
    if isinstance(a, dict):
        assert isinstance(b, dict), where
        assert set(a) == set(b), f"{where}: keys differ {set(a) ^ set(b)}"
        for k in a:
            same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray):
        b = np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{where}: {a} vs {b}"
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b), where
    else:
        assert a == b, f"{where}: {a!r} vs {b!r}"


def run_pair(base, n_envs, residual_kwargs, seed, min_ends, actions, seeds=None, max_steps=400,
             env_id=ENV):
    kw = dict(env_id=env_id, n_envs=n_envs, base=base, seed=seed, env_kwargs=KW,
              residual_kwargs=residual_kwargs, seeds=seeds)
    vb, vd = make_vec_env(**kw, batched=True), make_vec_env(**kw, batched=False)
    same(vb.reset(), vd.reset(), "reset obs")
    for i in range(n_envs):
        same(vb.reset_infos[i], vd.reset_infos[i], f"reset_infos[{i}]")
    ends = np.zeros(n_envs, int)
    n_term = n_mid = 0
    for t in range(max_steps):
        a = actions(t)
        ob, rb, db, ib = vb.step(a)
        od, rd, dd, idd = vd.step(a)
        same(ob, od, f"obs at step {t}")
        same(rb, rd, f"rewards at step {t}")
        same(db, dd, f"dones at step {t}")
        for i in range(n_envs):
            same(ib[i], idd[i], f"step {t} infos[{i}]")
            if db[i]:
                same(vb.reset_infos[i], vd.reset_infos[i], f"step {t} reset_infos[{i}]")
                n_term += not ib[i]["TimeLimit.truncated"]
                n_mid += ib[i]["u_applied"].shape[0] < 10
        ends += db
        if ends.min() >= min_ends:
            break
    assert ends.min() >= min_ends, ends
    assert n_mid >= n_envs, "episodes must end part-way through a hold"
    vb.close()
    vd.close()
    return ends, n_term


@pytest.mark.parametrize(("env_id", "base"), [(ENV, "pi"), (ENV, "blf_dsc"), ("ehagym/EHA-v0", "qlf_dob")])
def test_batched_equals_dummy_across_truncations(env_id, base):
    rng = np.random.default_rng(1)
    n_act = 2 if env_id == ENV else 1
    acts = rng.uniform(-1, 1, (400, 3, n_act)).astype(np.float32)
    ends, _ = run_pair(base, 3, {"scale": 0.05}, seed=11, min_ends=2, actions=lambda t: acts[t],
                       env_id=env_id)
    assert (ends >= 2).all()


@pytest.mark.parametrize("tv_weight", [0.0, 0.01])
def test_batched_equals_dummy_across_terminations_mid_hold(tv_weight):
    # pure RL with the full valve range and random actions: end-stop and cavitation terminations at
    # any env step of a hold, beside the truncations, and scheduled episode seeds; with the TV(u)
    # penalty, whose previous command is carried across decisions and restarts with each episode
    rng = np.random.default_rng(2)
    acts = np.sign(rng.uniform(-1, 1, (400, 4, 2))).astype(np.float32)
    acts = np.repeat(acts[::8], 8, axis=0)  # held for 80 ms: the arm runs into its stops
    ends, n_term = run_pair(None, 4, {"scale": 1.0, "tv_weight": tv_weight}, seed=5, min_ends=3,
                            actions=lambda t: acts[t], seeds=range(20_000, 20_050))
    assert n_term >= 2, "the run must contain terminations (not only truncations)"


def test_batched_equals_dummy_with_the_tv_penalty_on_a_base():
    rng = np.random.default_rng(7)
    acts = rng.uniform(-1, 1, (400, 3, 2)).astype(np.float32)
    run_pair("blf_dsc", 3, {"scale": 0.05, "tv_weight": 0.02}, seed=13, min_ends=2, actions=lambda t: acts[t])


def test_vecmonitor_statistics_equal_single_envs():
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.residual.wrapper import ResidualWrapper

    n = 3
    vb = VecMonitor(make_vec_env(ENV, n, base="pi", seed=4, env_kwargs=KW, residual_kwargs={"scale": 0.05}),
                    info_keywords=("mean_abs_error_mm",))
    singles = [Monitor(ResidualWrapper(gym.make(ENV, **KW), base="pi", scale=0.05),
                       info_keywords=("mean_abs_error_mm",)) for _ in range(n)]
    obs_b = vb.reset()
    obs_s = [env.reset(seed=4 + i)[0] for i, env in enumerate(singles)]
    same(obs_b, np.stack(obs_s))
    rng = np.random.default_rng(3)
    eps_b, eps_s = [[] for _ in range(n)], [[] for _ in range(n)]
    for _ in range(60):
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        _, _, done, infos = vb.step(a)
        for i in range(n):
            if done[i]:
                eps_b[i].append(infos[i]["episode"])
            _, _, te, tr, info = singles[i].step(a[i])
            if te or tr:
                eps_s[i].append(info["episode"])
                singles[i].reset()
    for i in range(n):
        assert len(eps_b[i]) == len(eps_s[i]) >= 2
        for eb, es in zip(eps_b[i], eps_s[i], strict=True):
            assert eb["l"] == es["l"]
            assert eb["mean_abs_error_mm"] == es["mean_abs_error_mm"]
            # VecMonitor sums float32 rewards, Monitor the float rewards rounded to 1e-6
            assert eb["r"] == pytest.approx(es["r"], rel=1e-5, abs=1e-5)


def test_vecnormalize_save_load_round_trip(tmp_path):
    from stable_baselines3.common.vec_env import VecNormalize

    def venv():
        return make_vec_env(ENV, 2, base="pi", seed=7, env_kwargs=KW, residual_kwargs={"scale": 0.05})

    vn = VecNormalize(venv(), norm_obs=True, norm_reward=True, gamma=0.98)
    vn.reset()
    rng = np.random.default_rng(4)
    for _ in range(30):
        vn.step(rng.uniform(-1, 1, (2, 2)).astype(np.float32))
    path = tmp_path / "vecnormalize.pkl"
    vn.save(str(path))
    loaded = VecNormalize.load(str(path), venv())
    assert np.array_equal(loaded.obs_rms.mean, vn.obs_rms.mean)
    assert np.array_equal(loaded.obs_rms.var, vn.obs_rms.var)
    assert loaded.obs_rms.count == vn.obs_rms.count
    assert np.array_equal(loaded.ret_rms.var, vn.ret_rms.var)
    raw = vn.get_original_obs()
    assert np.array_equal(loaded.normalize_obs(raw), vn.normalize_obs(raw))
    # two loads of the file on fresh envs drive identically
    again = VecNormalize.load(str(path), venv())
    loaded.training = again.training = False
    same(loaded.reset(), again.reset())
    for _ in range(25):  # across an episode end
        a = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        o1, r1, d1, _ = loaded.step(a)
        o2, r2, d2, _ = again.step(a)
        same(o1, o2)
        same(r1, r2)
        same(d1, d2)
    assert np.isfinite(o1).all() and np.abs(o1).max() <= vn.clip_obs


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_smoke_training_through_the_vec_env(tmp_path, algo):
    import stable_baselines3 as sb3
    import torch as th
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor, VecNormalize

    th.set_num_threads(1)
    venv = VecNormalize(VecCheckNan(VecMonitor(make_vec_env(
        ENV, 4, base="blf_dsc", seed=0, env_kwargs=KW, residual_kwargs={"scale": 0.02},
        seeds=range(100_000, 100_100)), info_keywords=("mean_abs_error_mm",)), raise_exception=True))
    ev_vec = make_vec_env(ENV, 1, base="blf_dsc", env_kwargs=KW, seeds=[7], cycle=True)
    eval_env = VecNormalize(VecCheckNan(VecMonitor(ev_vec)), training=False, norm_reward=False)
    if algo == "ppo":
        model = sb3.PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu",
                        policy_kwargs={"net_arch": [16]})
    else:
        model = sb3.SAC("MlpPolicy", venv, learning_starts=64, batch_size=32, buffer_size=1000, seed=0,
                        device="cpu", policy_kwargs={"net_arch": [16]})
    cb = EvalCallback(eval_env, eval_freq=32, n_eval_episodes=1, log_path=str(tmp_path), verbose=0)
    model.learn(total_timesteps=256, callback=cb)
    assert model.num_timesteps >= 256
    ev = np.load(tmp_path / "evaluations.npz")
    assert len(ev["timesteps"]) >= 1 and np.isfinite(ev["results"]).all()
    # the VecMonitor saw whole episodes: 256 decisions of 4 envs, 21 decisions per episode
    ep_info = list(model.ep_info_buffer)
    assert len(ep_info) >= 4 and all(e["l"] == 21 for e in ep_info)


# ---- safe residual: a non-finite policy output applies the base command ---------------------------
def test_nonfinite_residual_applies_the_base_command_and_is_counted():
    import gymnasium as gym

    from agents.residual.wrapper import ResidualWrapper

    env = ResidualWrapper(gym.make(ENV, **KW), base="pi", scale=0.05)
    env.reset(seed=2)
    _, _, _, _, info = env.step(np.array([0.5, -0.5], np.float32))
    assert info["residual_nonfinite"] is False and not np.array_equal(info["u_applied"], info["u_base"])
    for k, bad in enumerate(([np.nan, 0.3], [0.2, np.inf], [-np.inf, np.nan])):
        _, r, _, _, info = env.step(np.array(bad, np.float32))
        assert info["residual_nonfinite"] is True and info["residual_nonfinite_count"] == k + 1
        assert np.array_equal(info["u_applied"], info["u_base"]) and not info["residual"].any()
        assert np.isfinite(r)
    _, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["residual_nonfinite"] is False and info["residual_nonfinite_count"] == 3
    env.reset()
    _, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["residual_nonfinite_count"] == 0


def test_batched_equals_dummy_with_nonfinite_actions():
    rng = np.random.default_rng(5)
    acts = rng.uniform(-1, 1, (400, 3, 2)).astype(np.float32)
    acts[rng.uniform(size=(400, 3)) < 0.2, 0] = np.nan
    acts[rng.uniform(size=(400, 3)) < 0.1, 1] = -np.inf
    run_pair("blf_dsc", 3, {"scale": 0.05}, seed=21, min_ends=2, actions=lambda t: acts[t])


def test_harness_counts_nonfinite_residual_outputs(monkeypatch):
    import stable_baselines3 as sb3

    from ehagym.evaluation.runner import evaluate

    def diverged(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full((1, 2), np.nan, np.float32), state  # a policy whose weights went non-finite

    monkeypatch.setattr(sb3.SAC, "predict", diverged)
    kw = {"randomize": True, "episode_length": 0.3}
    spec = "residual:models/residual_pi_sac"
    res = evaluate([spec, "pi"], ENV, [6000, 6001], env_kwargs=kw, transient=0.05, workers=1)
    by = {(e.controller, e.seed): e for e in res.episodes}
    for seed in (6000, 6001):
        r, p = by[(spec, seed)], by[("pi", seed)]
        assert r.status == p.status == "ok", r.reason
        assert r.controller_counts == {"residual_nonfinite": 30}  # every decision of 0.3 s
        assert p.controller_counts == {}
        assert [a.as_dict() for a in r.actuators] == [a.as_dict() for a in p.actuators]  # the base exactly
    again = type(r).from_dict(r.to_dict())
    assert again.controller_counts == r.controller_counts


def test_running_sum_adds_each_rows_steps_one_after_the_other():
    # what makes a row's reward independent of how long the other rows of its hold ran
    from agents.residual.core import running_sum

    rng = np.random.default_rng(0)
    x = rng.normal(size=(10, 5, 2)) * 10.0 ** rng.integers(-8, 9, size=(10, 5, 2))
    m = np.array([10, 1, 6, 3, 10])
    start = rng.normal(size=(5, 2))
    got = running_sum(x, m, start)
    for i in range(5):
        s = start[i].copy()
        for k in range(m[i]):
            s += x[k, i]
        assert np.array_equal(got[i], s), i
    # (1 + 1e16) - 1e16 = 0 in float64, 1 + (1e16 - 1e16) = 1
    assert running_sum(np.array([[1e16], [-1e16]]), np.array([2]), np.array([1.0]))[0] == 0.0
