"""Reference rollouts that pin the default episode, the reward and the randomized draws bit for bit.

``python tests/episode_fixture.py OUT.json`` writes, for each case of :data:`CASES`, the episode
record, every step's reward (as ``float.hex``), the final observation and true state and the
termination reason of a proportional feedback on the observed error (no controller package, so
the rollout depends on the environment alone). ``tests/data/episodes_v0.json`` was written this way
by the environment version that defined ``-v0``'s episodes; ``tests/test_envs.py`` replays the
cases and asks for the same numbers.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import gymnasium as gym
import numpy as np

import ehagym  # noqa: F401  (registers the environments)
from ehagym.envs import layout

#: (name, env id, env kwargs, seed, steps)
CASES: tuple[tuple[str, str, dict[str, Any], int, int], ...] = (
    ("eha_default", "ehagym/EHA-v0", {}, 0, 400),
    ("eha_randomized", "ehagym/EHA-v0", {"randomize": True}, 3, 400),
    ("arm_default", "ehagym/HydraulicArm-v0", {}, 0, 400),
    ("arm_randomized", "ehagym/HydraulicArm-v0", {"randomize": True, "episode_length": 3.0}, 1092, 400),
    ("arm_randomized_bench", "ehagym/HydraulicArm-v0",
     {"randomize": True, "sensors": "bench", "episode_length": 3.0}, 1007, 400),
    # a gain far too high: the valve saturates, the pressures leave their bounds (constraint term)
    ("arm_saturating", "ehagym/HydraulicArm-v0", {"randomize": True, "episode_length": 3.0}, 1012, 400),
    # positive feedback: drives a cylinder into its end stop (termination and its reward term)
    ("arm_end_stop", "ehagym/HydraulicArm-v0", {"randomize": True, "episode_length": 3.0}, 5, 2000),
    ("eha_end_stop", "ehagym/EHA-v0", {}, 1, 2000),
)
#: Proportional gain on the observed error [1 / (scaled error)] per case (default 0.05).
GAINS = {"arm_saturating": 3.0, "arm_end_stop": -3.0, "eha_end_stop": -3.0}


def _hex(x: Any) -> list[str]:
    return [float(v).hex() for v in np.asarray(x, dtype=float).reshape(-1)]


def rollout(name: str, env_id: str, kwargs: dict[str, Any], seed: int, steps: int,
            record: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one case (drawn from ``seed``, or replayed from ``record``); return its record, rewards,
    final observation/state and the end."""
    env = gym.make(env_id, **kwargs)
    n = env.unwrapped.n_actuators
    obs, info = env.reset(seed=seed, options=None if record is None else {"episode": record})
    gain = GAINS.get(name, 0.05)
    idx = [layout.index("e", i) for i in range(n)]
    rewards: list[float] = []
    reason = ""
    for _ in range(steps):
        a = np.clip(-gain * obs[idx], -1.0, 1.0).astype(np.float32)
        obs, r, term, trunc, step_info = env.step(a)
        rewards.append(r)
        if term or trunc:
            reason = str(step_info["termination_reason"])
            break
    out = {
        "record": json.loads(json.dumps(info["episode"])),
        "backend": env.unwrapped.backend,
        "rewards": _hex(rewards),
        "obs": _hex(obs),
        "state": _hex(env.unwrapped.state),
        "steps": len(rewards),
        "termination_reason": reason,
    }
    env.close()
    return out


def main(path: str) -> None:
    """Write every case of :data:`CASES` to ``path`` (JSON)."""
    data = {c[0]: rollout(*c) for c in CASES}
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=1)


if __name__ == "__main__":
    main(sys.argv[1])
