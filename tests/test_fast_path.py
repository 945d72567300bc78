"""The single env is a batch of one: its row-0 info against the batched info + ``unbatch``.

``HydraulicEnv.step`` runs the one compiled step (``BatchSim.step``) on a batch of one and builds its
info directly from row 0 of the kernel's arrays (``single=True``); the batched info followed by
``unbatch`` (what the vector env's rows give) must be the same, bit for bit: observations,
rewards, flags and every info entry, with its type.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ehagym

IDS = ehagym.ENV_IDS


def _same(a: Any, b: Any, where: str) -> None:
    assert type(a) is type(b), f"{where}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict):
        assert list(a) == list(b), f"{where}: keys {list(a)} vs {list(b)}"
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
        # bitwise: the same float64 / float32 words (NaN-safe, signed zeros count)
        assert a.tobytes() == b.tobytes(), f"{where}: {a} vs {b}"
    elif isinstance(a, float):
        assert np.float64(a).tobytes() == np.float64(b).tobytes(), f"{where}: {a!r} vs {b!r}"
    else:
        assert a == b, f"{where}: {a!r} vs {b!r}"


def _rollout(
    env_id: str, lean: bool, n_steps: int, backend: str, episode_length: float, **kwargs: Any
) -> list[tuple]:
    env = gym.make(env_id, backend=backend, episode_length=episode_length, **kwargs)
    if not lean:  # the batched info of the same step, unbatched
        from ehagym.envs._core import unbatch

        sim = env.unwrapped._sim
        sim_step, sim_observe = sim.step, sim.observe_reset

        def batched_step(actions: np.ndarray, skip: Any = None, single: bool = False) -> tuple:
            obs, rew, term, trunc, info = sim_step(actions, skip)
            return obs[0], float(rew[0]), bool(term[0]), bool(trunc[0]), unbatch(info)

        def batched_observe(envs: np.ndarray, single: bool = False) -> tuple:
            obs, info = sim_observe(envs)
            return obs[0], unbatch(info)

        sim.step, sim.observe_reset = batched_step, batched_observe
    rng = np.random.default_rng(3)
    out = []
    obs, info = env.reset(seed=11)
    ends = 0
    for k in range(n_steps):
        # saturating actions most of the time (end stops, cavitation), some gentle ones
        scale = 3.0 if k % 50 < 40 else 0.2
        a = (scale * rng.uniform(-1.0, 1.0, env.action_space.shape)).astype(np.float32)
        step = env.step(a)
        out.append(step)
        if step[2] or step[3]:
            ends += 1
            out.append(env.reset())
    env.close()
    assert ends >= 2  # episode ends (termination or truncation) are part of the comparison
    return out


def _backends(env_id: str) -> list[tuple[str, int, float]]:
    """(backend, steps, episode length [s]) of each run; every run crosses at least two episode ends."""
    return [("auto", 600, 0.12)]


@pytest.mark.parametrize("sensors", [None, "bench"])
@pytest.mark.parametrize("randomize", [False, True])
@pytest.mark.parametrize("env_id", IDS)
def test_single_env_info_matches_batched_info(env_id: str, randomize: bool, sensors: str | None) -> None:
    for backend, n, episode_length in _backends(env_id):
        kw: dict[str, Any] = {"randomize": randomize}
        if sensors is not None:
            kw["sensors"] = sensors
        lean = _rollout(env_id, True, n, backend, episode_length, **kw)
        ref = _rollout(env_id, False, n, backend, episode_length, **kw)
        assert len(lean) == len(ref)
        for k, (a, b) in enumerate(zip(lean, ref, strict=True)):
            assert len(a) == len(b)
            for j, (x, y) in enumerate(zip(a, b, strict=True)):
                _same(x, y, f"{backend} step {k} item {j}")
