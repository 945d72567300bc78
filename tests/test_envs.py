"""The Gymnasium environments: API conformance, episode definition, seeding, replay, errors."""

from __future__ import annotations

import copy
import doctest
import json
import pickle
import warnings
from pathlib import Path

import episode_fixture
import gymnasium as gym
import numpy as np
import pytest
from _extras import require_extra
from gymnasium.utils.env_checker import check_env

import ehagym
from ehagym.envs import layout
from ehagym.envs._core import upgrade_record
from ehagym.physics import eha
from ehagym.physics.params import EHAParams
from ehagym.spec import SpecError

ROOT = Path(__file__).resolve().parents[1]
IDS = ehagym.ENV_IDS


def _fast(env_id: str = "ehagym/EHA-v0") -> bool:
    return gym.make(env_id).unwrapped.backend == "numba"


def _steps(n_fast: int, n_slow: int, env_id: str = "ehagym/EHA-v0") -> int:
    """Rollout lengths: long with the compiled path, short on the (slow, ~0.1 s/step) numpy path."""
    return n_fast if _fast(env_id) else n_slow


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_no_warnings(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env_no_warnings(env_id: str) -> None:
    require_extra("rl")
    from stable_baselines3.common import env_checker as sb3_checker

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env)
    env.close()


def test_every_listed_env_is_registered_and_makes() -> None:
    assert len(ehagym.ENV_IDS) == 2
    for env_id in ehagym.ENV_IDS:
        assert env_id in gym.registry, f"{env_id} is in ehagym.ENV_IDS but not registered"
        env = gym.make(env_id)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_registration(env_id: str) -> None:
    spec = gym.spec(env_id)
    assert spec.max_episode_steps == 10_000
    assert spec.vector_entry_point is not None
    env = gym.make(env_id)
    u = env.unwrapped
    assert u.dt == 1e-3 and u.max_steps == 10_000
    n = u.n_actuators
    assert env.action_space == gym.spaces.Box(-1, 1, (n,), np.float32)
    assert env.observation_space.shape == (n * layout.N_FIELDS,)
    assert np.all(np.isfinite(env.observation_space.high))
    assert u.k_c1 == 1e-3
    lo, hi = u.x3bar_bounds
    for p in u.nominal_actuator_params:
        assert isinstance(p, EHAParams)
        assert p.x3bar_bounds[0] + 1e5 == pytest.approx(lo) and p.x3bar_bounds[1] - 1e5 == pytest.approx(hi)


def _rollout(env: gym.Env, seed: int, n: int, action_seed: int = 0, scale: float = 0.05) -> list:
    out = []
    obs, info = env.reset(seed=seed)
    out.append((obs, info["true_state"]))
    rng = np.random.default_rng(action_seed)
    for _ in range(n):
        a = rng.uniform(-scale, scale, env.action_space.shape).astype(np.float32)
        obs, r, te, tr, info = env.step(a)
        out.append((obs, r, te, tr, info["true_state"], info["measured"]["p_a"]))
        if te or tr:
            break
    return out


def _same(a: list, b: list) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            if not np.array_equal(np.asarray(u), np.asarray(v)):
                return False
    return True


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_trajectory_bit_for_bit(env_id: str) -> None:
    kw = dict(randomize=True, sensors="bench", reference="random")
    n = _steps(300, 5, env_id)
    a = _rollout(gym.make(env_id, **kw), seed=7, n=n)
    b = _rollout(gym.make(env_id, **kw), seed=7, n=n)
    c = _rollout(gym.make(env_id, **kw), seed=8, n=n)
    assert _same(a, b)
    assert not _same(a, c)


@pytest.mark.parametrize("env_id", IDS)
def test_episode_record_replays_exactly(env_id: str) -> None:
    kw = dict(randomize=True, sensors="bench", reference="random")
    env = gym.make(env_id, **kw)
    _, info = env.reset(seed=11)
    record = info["episode"]
    # a plain record: picklable and JSON-serializable
    assert pickle.loads(pickle.dumps(record)) == record
    assert json.loads(json.dumps(record)) == record
    n = _steps(200, 4, env_id)
    a = _rollout(env, seed=11, n=n)
    other = gym.make(env_id, **kw)
    other.reset(seed=999)  # a different generator state: the record alone must fix the episode
    obs, info2 = other.reset(options={"episode": copy.deepcopy(record)})
    assert info2["episode"] == record
    b = [(obs, info2["true_state"])]
    rng = np.random.default_rng(0)
    for _ in range(len(a) - 1):
        act = rng.uniform(-0.05, 0.05, other.action_space.shape).astype(np.float32)
        o, r, te, tr, inf = other.step(act)
        b.append((o, r, te, tr, inf["true_state"], inf["measured"]["p_a"]))
    assert _same(a, b)


def test_randomize_draws_plants_within_the_paper_bounds() -> None:
    from ehagym.scenario.randomization import PAPER_THETA_BOUNDS

    env = gym.make("ehagym/EHA-v0", randomize=True)
    thetas = []
    for s in range(20):
        _, info = env.reset(seed=s)
        p = EHAParams(**info["episode"]["plant"])
        thetas.append(p.theta)
        assert env.unwrapped.nominal_actuator_params == (EHAParams(),)  # never the truth
    thetas = np.array(thetas)
    for j, (lo, hi) in enumerate(PAPER_THETA_BOUNDS.values()):
        assert np.all(thetas[:, j] >= lo * (1 - 1e-9)) and np.all(thetas[:, j] <= hi * (1 + 1e-9))
        assert thetas[:, j].std() > 0.1 * (hi - lo)
    nominal = gym.make("ehagym/EHA-v0")
    _, info = nominal.reset(seed=0)
    assert EHAParams(**info["episode"]["plant"]) == EHAParams()


@pytest.mark.parametrize("env_id", IDS)
def test_bad_actions_raise_before_physics(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    n = env.unwrapped.n_actuators
    state = env.unwrapped.state
    for bad in (
        np.full(n, np.nan, np.float32),
        np.full(n, np.inf, np.float32),
        np.zeros(n + 1, np.float32),
        np.zeros((1, n), np.float32),
        "left",
    ):
        with pytest.raises(ValueError, match="action"):
            env.unwrapped.step(bad)
    assert np.array_equal(env.unwrapped.state, state)  # nothing reached the physics
    assert env.unwrapped.t == 0.0


@pytest.mark.parametrize("env_id", IDS)
def test_out_of_range_actions_are_clipped(env_id: str) -> None:
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    n = env.n_actuators
    _, _, _, _, info = env.step(np.full(n, 3.0, np.float32))
    np.testing.assert_array_equal(info["u"], np.full(n, 10.0))
    obs, _, _, _, info = env.step(np.full(n, -7.0, np.float32))
    np.testing.assert_array_equal(info["u"], np.full(n, -10.0))
    assert layout.decode(obs, n)["u_prev"] == pytest.approx(-np.ones(n))


@pytest.mark.parametrize("env_id", IDS)
def test_bad_options_raise_naming_the_key(env_id: str) -> None:
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    rec = info["episode"]
    with pytest.raises(ValueError, match="frobnicate"):
        env.reset(options={"frobnicate": 1})
    with pytest.raises(ValueError, match="start"):
        env.reset(options={"start": "sideways"})
    bad = copy.deepcopy(rec)
    del bad["sensor_seed"]
    with pytest.raises(ValueError, match="sensor_seed"):
        env.reset(options={"episode": bad})
    bad = copy.deepcopy(rec)
    bad["colour"] = "red"
    with pytest.raises(ValueError, match="colour"):
        env.reset(options={"episode": bad})
    bad = copy.deepcopy(rec)
    bad["reference"][0]["type"] = "square"
    with pytest.raises(ValueError, match="reference"):
        env.reset(options={"episode": bad})
    with pytest.raises(ValueError, match="episode"):
        env.reset(options={"episode": "yesterday"})


def test_bad_plant_key_in_record_raises() -> None:
    env = gym.make("ehagym/EHA-v0")
    _, info = env.reset(seed=0)
    bad = copy.deepcopy(info["episode"])
    bad["plant"]["mass"] = 3.0
    with pytest.raises(ValueError, match="mass"):
        env.reset(options={"episode": bad})
    bad = copy.deepcopy(info["episode"])
    bad["plant"]["b"] = -1.0
    with pytest.raises(ValueError, match="b"):
        env.reset(options={"episode": bad})


def test_bad_constructor_arguments_raise() -> None:
    with pytest.raises(ValueError, match="backend"):
        gym.make("ehagym/EHA-v0", backend="fortran")
    with pytest.raises(ValueError, match="preset"):
        gym.make("ehagym/EHA-v0", reference="triangle")
    with pytest.raises(ValueError, match="sensors"):
        gym.make("ehagym/EHA-v0", sensors={"gps": True})
    with pytest.raises(ValueError, match="control_period"):
        gym.make("ehagym/EHA-v0", control_period=-1e-3)
    with pytest.raises(ValueError, match="reward_weights"):
        gym.make("ehagym/EHA-v0", reward_weights={"speed": 1.0})


@pytest.mark.parametrize("env_id", IDS)
def test_reward_is_the_sum_of_its_terms(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(_steps(100, 4, env_id)):
        _, r, te, tr, info = env.step(rng.uniform(-0.3, 0.3, env.action_space.shape).astype(np.float32))
        terms = info["reward_terms"]
        assert set(terms) == {"tracking", "action", "smoothness", "constraint", "termination"}
        assert r == sum(terms.values())
        assert all(v <= 0.0 for v in terms.values())
        if te or tr:
            break


def test_termination_penalty_sized_against_episode_length() -> None:
    # start at rest at the edge of the usable window, 11 mm from the end stop
    from ehagym.scenario.references import Sine

    # (integrator="rk4": the adaptive one takes ~70 sub-steps per ms with the valve pinned open,
    # which is slow on the numpy path; the penalty bookkeeping does not depend on it)
    env = gym.make(
        "ehagym/EHA-v0", episode_length=1.0, reference=Sine(amplitude=0.0, offset=0.029), integrator="rk4"
    )
    env.reset(seed=0)
    w = env.unwrapped.config.reward.weights
    k = 0
    while k < 1000:
        k += 1
        _, r, te, tr, info = env.step(np.array([1.0], np.float32))  # full valve: the piston hits the stop
        if te:
            break
    assert te and not tr
    assert info["termination_reason"] in ("end_stop", "cavitation")
    remaining = env.unwrapped.max_steps - k
    assert info["reward_terms"]["termination"] == pytest.approx(-w.step_bound * remaining)
    # the whole episode never pays better than staying alive at the worst per-step reward
    assert r <= -w.step_bound * remaining


def test_initial_state_on_the_reference() -> None:
    env = gym.make("ehagym/EHA-v0")
    obs, info = env.reset(seed=0)
    assert info["e"][0] == 0.0 and info["y_d"][0] == 0.0
    assert info["ydot"][0] == pytest.approx(0.029 * 1.4 * np.pi)
    c = info["constraints"]
    assert c["z1"][0] < 0 and c["x3bar_upper"][0] < 0 and c["x3bar_lower"][0] < 0
    p = env.unwrapped.nominal_actuator_params[0]
    x = info["true_state"]
    # the force the motion and the load need: m y'' + b y' + K y + F_L at t = 0 (y'' = 0 here)
    force = x[2] * p.A_a - x[3] * p.A_b
    assert force == pytest.approx(p.b * x[1] + 300.0, rel=1e-9)
    # the flows balance: the chamber pressures start steady (the volume change aside)
    d = eha.derivative(x, x[4] / p.K_sv, 300.0, p)
    assert abs(d[2]) < 1e3 and abs(d[3]) < 1e3  # Pa/s, against ~1e7 Pa/s of a tracking transient
    assert np.all(np.abs(obs) <= 3.0)
    _, info = env.reset(seed=0, options={"start": "rest"})
    assert info["ydot"][0] == 0.0 and info["episode"]["start"] == "rest"
    rest = gym.make("ehagym/EHA-v0", start="rest")
    _, info2 = rest.reset(seed=0)
    np.testing.assert_array_equal(info["true_state"], info2["true_state"])


def test_truncated_by_the_time_limit() -> None:
    env = gym.make("ehagym/EHA-v0", episode_length=0.01)
    env.reset(seed=0)
    for k in range(1, 11):
        _, _, te, tr, info = env.step(np.zeros(1, np.float32))
        assert not te
        assert tr == (k == 10)
    assert info["t"] == pytest.approx(0.01)


def test_info_contract() -> None:
    env = gym.make("ehagym/EHA-v0")
    _, info0 = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(1, np.float32))
    for key in (
        "true_state",
        "y",
        "y_d",
        "e",
        "x3bar",
        "u",
        "load_force",
        "constraints",
        "feasibility_margin",
        "reward_terms",
        "n_clipped_obs",
        "measured",
        "reference",
        "termination_reason",
        "t",
    ):
        assert key in info, key
    for key in ("true_state", "y", "y_d", "e", "x3bar", "constraints", "feasibility_margin", "episode"):
        assert key in info0, key
    assert set(info["constraints"]) == {"z1", "x3bar_upper", "x3bar_lower", "cavitation", "end_stop"}
    assert info["p_a"][0] == info["true_state"][2] and info["p_b"][0] == info["true_state"][3]
    assert info["constraints"]["cavitation"][0] == -0.5e5 - min(info["p_a"][0], info["p_b"][0])
    assert info["constraints"]["end_stop"][0] == abs(info["y"][0]) - 0.04
    assert info["load_force"][0] == pytest.approx(300.0 + 100.0 * np.sin(2 * np.pi * 0.5e-3))
    assert info["reference"].shape == (5, 1)
    assert isinstance(info["n_clipped_obs"], int) and isinstance(info["feasibility_margin"], float)
    x3 = info["true_state"][2] - info["true_state"][3] * 1.25 / 2.01
    assert info["x3bar"][0] == pytest.approx(x3)
    assert info["constraints"]["z1"][0] == pytest.approx(abs(info["e"][0]) - 1e-3)


def _pi_action(obs: np.ndarray, n: int, integ: np.ndarray, dt: float) -> np.ndarray:
    d = layout.decode(obs, n)
    err = -d["e"]
    integ += err * dt
    return np.clip((100.0 * err + 15.0 * integ) / 10.0, -1, 1).astype(np.float32)


def test_nominal_tracking_observation_within_3_without_clipping() -> None:
    env = gym.make("ehagym/EHA-v0")
    obs, _ = env.reset(seed=0)
    integ = np.zeros(1)
    peak = np.abs(obs).max()
    for _ in range(_steps(2000, 100)):
        obs, _, te, tr, info = env.step(_pi_action(obs, 1, integ, 1e-3))
        assert not te
        assert info["n_clipped_obs"] == 0
        peak = max(peak, np.abs(obs).max())
    assert peak <= 3.0


def test_clipped_observation_entries_are_counted() -> None:
    # a 300 bar supply drives the cap-side pressure beyond the observation bound of 200 bar
    env = gym.make("ehagym/EHA-v0", params={"p_s": 3e7}, episode_length=1.0)
    env.reset(seed=0)
    counted = []
    for _ in range(100):
        obs, _, te, _, info = env.step(np.array([1.0], np.float32))
        assert env.observation_space.contains(obs)
        raw = info["measured"]["p_a"][0] / layout.SCALE[layout.index("p_a")]
        counted.append(info["n_clipped_obs"])
        assert (info["n_clipped_obs"] > 0) == (abs(raw) > layout.HIGH[layout.index("p_a")]) or abs(raw) > 10
        if te:
            break
    assert max(counted) > 0 and min(counted) == 0


def test_random_action_rollout_10s_stays_finite() -> None:
    """10 s of uniformly random actions (terminating and resetting as needed): every observation finite."""
    # for these seeds the first end-stop contact comes at step 393 (env 3): the short numpy-path run
    # still reaches one
    n_steps = _steps(10_000, 600)
    envs = gym.make_vec("ehagym/EHA-v0", num_envs=4, vectorization_mode="vector_entry_point")
    obs, _ = envs.reset(seed=0)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(n_steps):
        obs, r, te, tr, _ = envs.step(rng.uniform(-1, 1, (4, 1)).astype(np.float32))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r))
        assert envs.observation_space.contains(obs)
        ends += int(te.sum())
    assert ends > 0  # random full-scale commands do reach the end stops


def test_pickle_env_roundtrip() -> None:
    env = gym.make("ehagym/EHA-v0").unwrapped
    env.reset(seed=3)
    clone = pickle.loads(pickle.dumps(env))
    a = env.step(np.array([0.1], np.float32))
    b = clone.step(np.array([0.1], np.float32))
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]


def test_quickstart_doctest() -> None:
    path = ROOT / "docs" / "quickstart.md"
    result = doctest.testfile(str(path), module_relative=False, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize("env_id", IDS)
def test_ideal_tracking_states_fit_the_observation_scales(env_id: str) -> None:
    """States exactly on the default references (pressures from inverse dynamics) over the whole
    10 s period encode within +-3 (the layout's scales fit nominal tracking)."""
    from ehagym.physics import coupled

    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    ep = env._sim.episodes[0]
    t = np.arange(0.0, 10.0, 5e-3)
    ref = np.stack([r.evaluate(t) for r in ep.references], axis=-1)  # (5, T, n)
    n = env.n_actuators
    if n == 1:
        p = ep.params
        force = p.m * ref[2, :, 0] + p.b * ref[1, :, 0] + p.K * ref[0, :, 0] + ep.load.evaluate(t)
        p_a, p_b = eha.equilibrium_pressures(force, p)
        p_a, p_b, x_v = p_a[:, None], p_b[:, None], np.zeros((len(t), 1))
    else:
        x = coupled.equilibrium_state(ref[0], ep.params, ref[1], ref[2])
        p_a, p_b, x_v = x[:, [4, 7]], x[:, [5, 8]], x[:, [6, 9]]
    vals = {
        "y": ref[0],
        "ydot": ref[1],
        "p_a": p_a,
        "p_b": p_b,
        "x_v": x_v,
        "y_d": ref[0],
        "yd_1": ref[1],
        "yd_2": ref[2],
        "yd_3": ref[3],
        "yd_4": ref[4],
        "e": np.zeros_like(ref[0]),
        "u_prev": x_v / 7.9e-3,
    }
    obs = layout.encode(vals, n)
    assert np.abs(obs).max() <= 3.0


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_array_render_and_gif(env_id: str, tmp_path: Path) -> None:
    from ehagym.envs import render

    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frames = [env.render()]
    obs, *_ = env.step(np.full(env.action_space.shape, 0.5, np.float32))
    for _ in range(3):
        env.step(np.full(env.action_space.shape, 0.5, np.float32))
    frames.append(env.render())
    for f in frames:
        assert f.shape == (400, 600, 3) and f.dtype == np.uint8
        assert len(np.unique(f.reshape(-1, 3), axis=0)) > 10  # something is drawn
    assert not np.array_equal(frames[0], frames[1])  # the piston moved, the pressures changed
    # the chamber colours follow the pressure
    assert render.pressure_colour(0.0)[2] > render.pressure_colour(0.0)[0]
    assert render.pressure_colour(40e5)[0] > render.pressure_colour(40e5)[2]
    path = render.save_video(frames, tmp_path / "episode.gif", fps=10)
    import imageio.v3 as iio

    back = iio.imread(path, index=None)
    assert back.shape[0] == 2 and back.shape[1:3] == (400, 600)
    with pytest.raises(ValueError, match="gif"):
        render.save_video(frames, tmp_path / "episode.avi")
    env.close()
    env.close()  # twice is fine


def test_render_without_mode_warns_and_headless_human_mode_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    env = gym.make("ehagym/EHA-v0").unwrapped
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    human = gym.make("ehagym/EHA-v0", render_mode="human").unwrapped
    human.reset(seed=0)
    assert human.render() is None and human._renderer.headless
    human.close()


def test_gymnasium_check_env_with_render_check() -> None:
    env = gym.make("ehagym/EHA-v0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


# ---- the -v0 episodes, pinned -----------------------------------------------------------------
_FIXTURE = json.loads((ROOT / "tests" / "data" / "episodes_v0.json").read_text())


@pytest.mark.parametrize("case", [c[0] for c in episode_fixture.CASES])
def test_v0_episodes_are_unchanged_bit_for_bit(case: str) -> None:
    """Default and randomized episodes, rewards (constraint and termination terms included) as pinned."""
    spec = next(c for c in episode_fixture.CASES if c[0] == case)
    want = _FIXTURE[case]
    got = episode_fixture.rollout(*spec)
    assert got["record"] == upgrade_record(want["record"])  # the same draw in today's record layout
    _same_rollout(got, want)


@pytest.mark.parametrize("case", [c[0] for c in episode_fixture.CASES if c[0].startswith("arm_random")])
def test_v1_episode_records_replay_bit_for_bit(case: str) -> None:
    """A pinned record of version 1 (the arm's tip load as ``{"kind": ...}``) replays the same episode."""
    spec = next(c for c in episode_fixture.CASES if c[0] == case)
    want = _FIXTURE[case]
    assert want["record"]["version"] == 1 and "kind" in want["record"]["load"]
    got = episode_fixture.rollout(*spec, record=want["record"])
    assert got["record"] == upgrade_record(want["record"])
    _same_rollout(got, want)


def _same_rollout(got: dict, want: dict) -> None:
    assert (got["steps"], got["termination_reason"]) == (want["steps"], want["termination_reason"])
    if got["backend"] != want["backend"]:  # another physics path: the same to the integrator tolerance
        for key in ("rewards", "obs", "state"):
            a = np.array([float.fromhex(x) for x in got[key]])
            b = np.array([float.fromhex(x) for x in want[key]])
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
        return
    assert got["rewards"] == want["rewards"]
    assert got["obs"] == want["obs"]
    assert got["state"] == want["state"]


# ---- randomization presets --------------------------------------------------------------------
def test_paper_bounds_preset_draws_the_paper_bounds_and_is_selectable_three_ways() -> None:
    from ehagym.scenario import randomization as rz

    ARM = "ehagym/HydraulicArm-v0"
    kw = {"episode_length": 3.0}
    by_flag = gym.make(ARM, randomize="paper_bounds", **kw)
    by_name = gym.make(ARM, randomize=True, randomization="paper_bounds", **kw)
    by_dict = gym.make(ARM, randomize=True, randomization={"preset": "paper_bounds"}, **kw)
    cfg = rz.RandomizationConfig.paper_bounds(horizon=3.0)
    by_cfg = gym.make(ARM, randomize=True, randomization=cfg, **kw)
    default = gym.make(ARM, randomize=True, **kw)
    assert by_flag.unwrapped._model.randomization == rz.preset("paper_bounds", horizon=3.0)
    b_paper, b_default = [], []
    for seed in range(30):
        recs = [e.reset(seed=seed)[1]["episode"] for e in (by_flag, by_name, by_dict, by_cfg)]
        assert all(r == recs[0] for r in recs[1:])
        rec_d = default.reset(seed=seed)[1]["episode"]
        for joint in ("upper", "fore"):
            b_paper.append(recs[0]["plant"][joint]["b"])
            b_default.append(rec_d["plant"][joint]["b"])
            for key, (lo, hi) in rz.PAPER_THETA_BOUNDS.items():
                assert lo <= recs[0]["plant"][joint][key] <= hi
        # the same generator stream: only b's range differs, so the other theta draws coincide
        assert recs[0]["plant"]["upper"]["beta_e"] == rec_d["plant"]["upper"]["beta_e"]
        assert recs[0]["plant"]["m_payload"] == rec_d["plant"]["m_payload"]
    assert max(b_default) <= 2500.0 < max(b_paper) <= 3000.0
    assert min(b_paper) >= 1500.0
    # true keeps today's ranges; a preset dict can still change single fields
    assert default.unwrapped._model.randomization == rz.RandomizationConfig(horizon=3.0)
    env = gym.make(ARM, randomization={"preset": "paper_bounds", "m_payload": [1.0, 1.0]}, randomize=True)
    assert env.unwrapped._model.randomization.b == (1500.0, 3000.0)
    assert env.unwrapped._model.randomization.m_payload == (1.0, 1.0)


def test_paper_bounds_preset_in_the_vector_env_matches_the_single_env() -> None:
    from ehagym.envs.vector import HydraulicArmVectorEnv

    venv = HydraulicArmVectorEnv(num_envs=3, randomize="paper_bounds", episode_length=0.05)
    _, vinfo = venv.reset(seed=40)
    single = gym.make("ehagym/HydraulicArm-v0", randomize="paper_bounds", episode_length=0.05)
    for i in range(3):
        assert single.reset(seed=40 + i)[1]["episode"] == vinfo["episode"][i]


def test_randomization_preset_from_the_command_line() -> None:
    from ehagym.cli import apply_overrides
    from ehagym.evaluation.runner import make_env

    env_kw, _, _ = apply_overrides(["env.randomize=paper_bounds", "env.episode_length=3.0"], ["pi"])
    assert env_kw == {"randomize": "paper_bounds", "episode_length": 3.0}
    env = make_env("ehagym/HydraulicArm-v0", env_kw)
    assert env.unwrapped._model.randomization.b == (1500.0, 3000.0)
    env_kw, _, _ = apply_overrides(["env.randomize=true", "env.randomization.preset=paper_bounds"], ["pi"])
    assert make_env("ehagym/HydraulicArm-v0", env_kw).unwrapped._model.randomization.b == (1500.0, 3000.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"randomize": "paper"}, r"a randomization preset \['default', 'paper_bounds'\], got 'paper'"),
        ({"randomize": 2}, "randomize must be a bool"),
        ({"randomize": "paper_bounds", "randomization": "default"}, "disagree"),
        ({"randomize": True, "randomization": "wide"}, "randomization preset must be one of"),
        ({"randomize": True, "randomization": {"bb": 1}}, r"unknown key\(s\) \['bb'\].*preset"),
        ({"randomize": True, "randomization": {"preset": "paper_bounds", "b": [1000, 2000]}},
         "paper's bounds"),
    ],
)
def test_bad_randomization_presets_raise_naming_the_choices(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make("ehagym/HydraulicArm-v0", **kwargs)


def test_the_arm_takes_its_ranges_from_the_spec_resolved_once(monkeypatch) -> None:
    from ehagym.envs.arm_env import HydraulicArmEnv
    from ehagym.scenario import randomization as rz
    from ehagym.spec import ArmSpec

    spec = ArmSpec.from_kwargs(randomize="paper_bounds", episode_length=3.0)
    assert spec.ranges == rz.preset("paper_bounds", horizon=3.0)

    def again(*args, **kwargs):
        raise AssertionError("the ranges were resolved a second time")

    monkeypatch.setattr(rz, "resolve_randomization", again)
    assert HydraulicArmEnv(spec=spec)._model.randomization is spec.ranges


def test_eha_accepts_the_preset_names_with_its_paper_bounds_draws() -> None:
    recs = [gym.make("ehagym/EHA-v0", randomize=r).reset(seed=9)[1]["episode"]
            for r in (True, "paper_bounds")]
    assert recs[0] == recs[1]
    with pytest.raises(ValueError, match="randomization preset"):
        gym.make("ehagym/EHA-v0", randomize="wide")
    # the default preset's b range is the arm's: the single EHA cannot honour it, and says so
    with pytest.raises(SpecError, match=r"plant\.randomize \(argument randomize\): .*'default' sets "
                                        r"\{'b': \(1500\.0, 2500\.0\)\}"):
        gym.make("ehagym/EHA-v0", randomize="default")


# ---- terminate_on -----------------------------------------------------------------------------
def test_terminate_on_lets_an_episode_run_through_an_end_stop() -> None:
    """The end-stop case of the fixture: identical up to the stop; with [] it runs on, in contact."""
    name, env_id, kw, seed, steps = next(c for c in episode_fixture.CASES if c[0] == "arm_end_stop")
    want = _FIXTURE[name]
    n_stop = want["steps"]
    assert want["termination_reason"] == "end_stop"
    for spec in ([], ["cavitation"], ["non_finite"]):
        env = gym.make(env_id, terminate_on=spec, **kw)
        obs, _ = env.reset(seed=seed)
        idx = [layout.index("e", i) for i in range(2)]
        rewards, in_stop, terms = [], 0, []
        for _ in range(n_stop + 100):
            a = np.clip(3.0 * obs[idx], -1.0, 1.0).astype(np.float32)
            obs, r, term, trunc, info = env.step(a)
            rewards.append(r)
            terms.append(info["reward_terms"]["termination"])
            in_stop += bool((info["constraints"]["end_stop"] > 0.0).any())
            assert not term and info["termination_reason"] == ""
        got = [float(r).hex() for r in rewards[: n_stop - 1]]
        assert got == want["rewards"][: n_stop - 1]
        # the terminating step's reward without its termination term
        last = float.fromhex(want["rewards"][n_stop - 1])
        full = gym.make(env_id, **kw)
        o, _ = full.reset(seed=seed)
        for _ in range(n_stop):
            o, r, term, _, finfo = full.step(np.clip(3.0 * o[idx], -1.0, 1.0).astype(np.float32))
        assert term and r == last
        assert rewards[n_stop - 1] == pytest.approx(last - finfo["reward_terms"]["termination"], abs=1e-9)
        assert all(t == 0.0 for t in terms) and in_stop > 0


def test_terminate_on_end_stop_only_matches_the_default_on_an_end_stop() -> None:
    name, env_id, kw, seed, _ = next(c for c in episode_fixture.CASES if c[0] == "eha_end_stop")
    got = episode_fixture.rollout(name, env_id, {**kw, "terminate_on": ["end_stop"]}, seed, 2000)
    assert got["rewards"] == _FIXTURE[name]["rewards"] and got["termination_reason"] == "end_stop"


@pytest.mark.parametrize("env_id", IDS)
def test_terminate_on_validation(env_id: str) -> None:
    with pytest.raises(
        SpecError, match=r"termination.terminate_on.0 \(argument terminate_on\): Input should be 'end_stop', "
        r"'cavitation' or 'non_finite'; got 'end_stops'"
    ):
        gym.make(env_id, terminate_on=["end_stops"])
    with pytest.raises(SpecError, match=r"termination.terminate_on \(argument terminate_on\): Input should "
                       "be a valid tuple; got 3"):
        gym.make(env_id, terminate_on=3)

    def term(**kw):
        return gym.make(env_id, **kw).unwrapped.config.termination.terminate_on

    assert term(terminate_on="cavitation") == ("cavitation",)
    assert term(terminate_on=["non_finite", "end_stop"]) == ("end_stop", "non_finite")
    assert term() == ("end_stop", "cavitation", "non_finite")


def test_terminate_on_in_the_vector_env_matches_single_envs() -> None:
    from ehagym.envs.vector import HydraulicArmVectorEnv

    kw = {"randomize": True, "episode_length": 0.3, "terminate_on": []}
    venv = HydraulicArmVectorEnv(num_envs=2, **kw)
    singles = [gym.make("ehagym/HydraulicArm-v0", **kw) for _ in range(2)]
    ov, _ = venv.reset(seed=5)
    for i, e in enumerate(singles):
        assert np.array_equal(e.reset(seed=5 + i)[0], ov[i])
    idx = [layout.index("e", i) for i in range(2)]
    contact = 0
    for _ in range(200):  # positive feedback: the cylinders hit their end stops
        act = np.clip(3.0 * ov[:, idx], -1.0, 1.0).astype(np.float32)
        ov, rv, tv, _, iv = venv.step(act)
        for i, env in enumerate(singles):
            o, r, te, _, info = env.step(act[i])
            assert np.array_equal(o, ov[i]) and r == rv[i] and te == tv[i] == False  # noqa: E712
            for key, val in info["constraints"].items():
                assert np.array_equal(val, iv["constraints"][key][i]), key
            assert np.array_equal(info["p_a"], iv["p_a"][i])
        contact += int((iv["constraints"]["end_stop"] > 0).sum())
    assert contact > 0


def test_terminate_on_from_the_command_line() -> None:
    from ehagym.cli import apply_overrides
    from ehagym.evaluation.runner import make_env

    for text, want in (("[]", ()), ("[cavitation]", ("cavitation",)), ("end_stop", ("end_stop",))):
        env_kw, _, _ = apply_overrides([f"env.terminate_on={text}"], ["pi"])
        assert make_env("ehagym/HydraulicArm-v0", env_kw).unwrapped.config.termination.terminate_on == want


@pytest.mark.parametrize("env_id", ["ehagym/EHA-v0", "ehagym/HydraulicArm-v0"])
@pytest.mark.parametrize("action", [np.array([0.1 + 1j]), np.array([object()], dtype=object)],
                         ids=["complex", "object"])
def test_complex_and_object_actions_are_refused(env_id, action):
    env = gym.make(env_id, episode_length=0.1)
    env.reset(seed=0)
    n = env.action_space.shape[0]
    bad = np.resize(action, n)
    with pytest.raises(ValueError, match=f"real numbers.*dtype {bad.dtype}"):
        env.step(bad)
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", episode_length=0.1)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers"):
        venv.step(np.resize(action, (2, n)))
