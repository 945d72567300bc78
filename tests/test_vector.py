"""The batched vector environments: one physics call per batch, equal to N single envs, autoreset."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

import ehagym
from ehagym.envs.vector import EHAVectorEnv, HydraulicArmVectorEnv

IDS = list(ehagym.ENV_IDS)


def _fast(env_id: str) -> bool:
    return gym.make(env_id).unwrapped.backend == "numba"


def _compare_infos(single: dict, batched: dict, i: int) -> None:
    for key, v in single.items():
        if key in ("episode",):
            continue
        if isinstance(v, dict):
            _compare_infos(v, batched[key], i)
        else:
            assert np.array_equal(np.asarray(v), np.asarray(batched[key][i])), key


@pytest.mark.parametrize("env_id", IDS)
def test_vector_matches_single_envs_step_for_step(env_id: str) -> None:
    """Randomized plants, bench sensors, random references, autoreset: bit-identical to N single envs."""
    n = 3
    steps = 45 if _fast(env_id) else 12
    length = 0.02 if _fast(env_id) else 0.005  # short episodes so that autoreset happens
    kw = dict(randomize=True, sensors="bench", reference="random", episode_length=length)
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(env_id, **kw) for _ in range(n)]
    ov, iv = venv.reset(seed=42)
    for i, env in enumerate(singles):
        o, info = env.reset(seed=42 + i)
        assert np.array_equal(o, ov[i])
        assert info["episode"] == iv["episode"][i]
        _compare_infos(info, iv, i)
    rng = np.random.default_rng(0)
    done = [False] * n
    resets = 0
    for _ in range(steps):
        act = rng.uniform(-0.2, 0.2, (n, singles[0].action_space.shape[0])).astype(np.float32)
        ov, rv, tv, trv, iv = venv.step(act)
        for i, env in enumerate(singles):
            if done[i]:  # next-step autoreset
                o, info = env.reset()
                r, te, tr = 0.0, False, False
                assert iv["_new_episode"][i] and iv["new_episode"][i] == info["episode"]
                resets += 1
            else:
                o, r, te, tr, info = env.step(act[i])
            done[i] = te or tr
            assert np.array_equal(o, ov[i])
            assert r == rv[i] and te == tv[i] and tr == trv[i]
            _compare_infos(info, iv, i)
    assert resets > 0


@pytest.mark.parametrize("cls", [EHAVectorEnv, HydraulicArmVectorEnv])
def test_spaces_and_attributes(cls: type) -> None:
    venv = cls(num_envs=4)
    single = venv.single_action_space.shape[0]
    assert venv.action_space.shape == (4, single)
    assert venv.observation_space.shape == (4, venv.single_observation_space.shape[0])
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert venv.n_actuators == single and venv.dt == 1e-3 and venv.k_c1 == 1e-3
    assert len(venv.nominal_actuator_params) == single
    obs, info = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    assert info["episode"].shape == (4,) and info["_episode"].all()
    assert info["e"].shape == (4, single)
    obs, r, te, tr, info = venv.step(np.zeros((4, single), np.float32))
    assert r.shape == (4,) and te.dtype == np.bool_ and tr.dtype == np.bool_
    assert info["reward_terms"]["tracking"].shape == (4,)
    np.testing.assert_array_equal(r, sum(info["reward_terms"].values()))
    venv.close()


def test_one_physics_call_per_batch(monkeypatch: pytest.MonkeyPatch) -> None:
    """A vector step is one call of the compiled step kernel over all envs (physics included)."""
    from ehagym.envs import _kernels

    venv = EHAVectorEnv(num_envs=8, randomize=True)
    venv.reset(seed=0)
    calls = []
    original = _kernels.env_step

    def counting(parallel: bool, envs: np.ndarray, mode: int, *args: object) -> None:
        calls.append((len(envs), mode))
        return original(parallel, envs, mode, *args)

    monkeypatch.setattr(_kernels, "env_step", counting)
    for _ in range(3):
        venv.step(np.zeros((8, 1), np.float32))
    assert calls == [(8, _kernels.STEP)] * 3


def test_seeding_options_and_replay() -> None:
    venv = EHAVectorEnv(num_envs=3, randomize=True, reference="random")
    o1, i1 = venv.reset(seed=[5, 6, 7])
    o2, i2 = venv.reset(seed=5)
    assert np.array_equal(o1, o2)  # seed s gives sub-env i the seed s + i
    records = [copy.deepcopy(r) for r in i1["episode"]]
    o3, i3 = venv.reset(seed=123, options={"episode": records})
    assert np.array_equal(o1, o3) and list(i3["episode"]) == records
    # partial reset with a mask keeps the other sub-envs' observations
    venv.reset(seed=1)
    before, _ = venv.step(np.zeros((3, 1), np.float32))[0], None
    o4, i4 = venv.reset(seed=9, options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(o4[0], before[0]) and np.array_equal(o4[2], before[2])
    assert i4["_episode"].tolist() == [False, True, False]
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": [1, 0, 1]})
    with pytest.raises(ValueError, match="episode"):
        venv.reset(options={"episode": records[:2]})
    with pytest.raises(ValueError, match="bogus"):
        venv.reset(options={"bogus": 1})
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2])


def test_bad_actions_raise() -> None:
    venv = EHAVectorEnv(num_envs=2)
    venv.reset(seed=0)
    for bad in (np.zeros((2,), np.float32), np.full((2, 1), np.nan, np.float32), np.zeros((3, 1))):
        with pytest.raises(ValueError, match="action"):
            venv.step(bad)
    with pytest.raises(ValueError, match=r"unknown argument\(s\) \['frobnicate'\]; valid ones are \['back"):
        EHAVectorEnv(num_envs=2, frobnicate=True)


def test_autoreset_and_episode_statistics_wrapper() -> None:
    """Gymnasium's vector RecordEpisodeStatistics works on top (no clash on the 'episode' key)."""
    venv = gym.wrappers.vector.RecordEpisodeStatistics(EHAVectorEnv(num_envs=2, episode_length=0.005))
    venv.reset(seed=0)
    ended = 0
    for k in range(1, 13):
        obs, r, te, tr, info = venv.step(np.zeros((2, 1), np.float32))
        if k in (5, 11):
            assert tr.all() and "episode" in info and info["episode"]["l"].tolist() == [5, 5]
            ended += 1
        if k in (6, 12):  # the step after: reset instead of stepped
            assert info["_new_episode"].all() and (r == 0).all() and not tr.any()
            assert np.allclose(venv.env._sim.k, 0)
    assert ended == 2


def test_max_episode_steps_from_make_vec() -> None:
    venv = gym.make_vec(
        "ehagym/EHA-v0", num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=3
    )
    venv.reset(seed=0)
    trunc = [venv.step(np.zeros((2, 1), np.float32))[3].all() for _ in range(3)]
    assert trunc == [False, False, True]


def test_vector_render_rgb_array() -> None:
    venv = HydraulicArmVectorEnv(num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and all(f.shape == (400, 600, 3) and f.dtype == np.uint8 for f in frames)
    venv.close()


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_step_equals_serial_bit_for_bit(env_id: str) -> None:
    """The step kernel's ``prange`` variant (2 threads) equals the serial loop (``threads=1``)."""
    from ehagym.physics import jit

    n = jit.PARALLEL_MIN + 6
    kw = dict(randomize=True, sensors="bench", reference="random", episode_length=0.02)
    runs = []
    for threads in (2, 1):
        venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", threads=threads,
                            **kw)
        assert venv.unwrapped._sim.parallel == (threads > 1)
        rng = np.random.default_rng(1)
        out = [venv.reset(seed=7)]
        for _ in range(30):
            act = rng.uniform(-1.5, 1.5, (n, venv.single_action_space.shape[0])).astype(np.float32)
            out.append(venv.step(act))
        runs.append(out)
    for a, b in zip(*runs, strict=True):
        for x, y in zip(a, b, strict=True):
            if isinstance(x, dict):
                for key in x:
                    if key not in ("episode", "new_episode"):
                        _compare_dicts(x[key], y[key], key)
            else:
                assert np.asarray(x).tobytes() == np.asarray(y).tobytes()


def _compare_dicts(x: object, y: object, where: str) -> None:
    if isinstance(x, dict):
        assert isinstance(y, dict) and list(x) == list(y), where
        for k in x:
            _compare_dicts(x[k], y[k], f"{where}.{k}")
    else:
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), where


def test_pool_workers_run_one_thread() -> None:
    from ehagym.evaluation.executors import one_thread
    from ehagym.physics import jit

    before = jit.get_threads()
    try:
        one_thread()
        assert jit.get_threads() == 1
    finally:
        jit.set_threads(before)
    assert jit.get_threads() == before


def test_pickled_batch_keeps_its_packed_state_linked() -> None:
    """The step kernel updates the packed per-env state in place; after a pickle round trip (or a
    deep copy) the attributes must still be views of the packs, so both copies step alike."""
    import pickle

    venv = HydraulicArmVectorEnv(num_envs=3)
    venv.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        venv.step(rng.uniform(-1.0, 1.0, (3, 2)).astype(np.float32))
    twins = [pickle.loads(pickle.dumps(venv)), copy.deepcopy(venv)]
    for _ in range(10):
        a = rng.uniform(-1.0, 1.0, (3, 2)).astype(np.float32)
        ref = venv.step(a)
        for twin in twins:
            out = twin.step(a)
            assert np.array_equal(ref[0], out[0]) and np.array_equal(ref[1], out[1])
    for twin in twins:
        sim = twin._sim
        assert np.shares_memory(sim.k, sim._ik) and np.shares_memory(sim.a_prev, sim._st)
        assert np.array_equal(sim.k, venv._sim.k)
