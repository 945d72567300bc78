"""Per-env cost of the vector env at N = 256 against N = 1, in tracking and with random actions.

Prints JSON. Tracking: every sub-env runs a P law on its measured errors (``a = -50 V/m * e``,
vectorized), so the plant is in the regime the analytic controllers keep it in; random: uniform
actions in [-1, 1] (saturating, the stiffest regime for the physics). Rates are per CPU second of
this process.
"""

import json
import sys
import time

import gymnasium as gym
import numpy as np

import ehagym  # noqa: F401
from ehagym.envs import layout


def per_env_cost(env_id: str, n: int, steps: int, mode: str) -> float:
    env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    n_act = env.single_action_space.shape[0]
    t0 = time.process_time()
    for _ in range(steps):
        if mode == "random":
            a = rng.uniform(-1, 1, (n, n_act)).astype(np.float32)
        else:
            e = layout.decode(obs, n_act)["e"]
            a = np.clip(-50.0 * e, -1, 1).astype(np.float32)
        obs, *_ = env.step(a)
    dt = time.process_time() - t0
    env.close()
    return dt / (steps * n)


def main(quick: bool = False) -> dict:
    """Measure both envs in both regimes; return ``{env:mode: {...}}``."""
    out = {}
    for env_id in ("ehagym/EHA-v0", "ehagym/HydraulicArm-v0"):
        for mode in ("tracking", "random"):
            per_env_cost(env_id, 4, 20, mode)  # warm-up (compile, caches)
            c1 = per_env_cost(env_id, 1, 500 if quick else 2000, mode)
            c256 = per_env_cost(env_id, 256, 20 if quick else 80, mode)
            out[f"{env_id}:{mode}"] = {"us_per_env_step_n1": c1 * 1e6, "us_per_env_step_n256": c256 * 1e6,
                                       "ratio_n256_over_n1": c256 / c1}
    return out


if __name__ == "__main__":
    print(json.dumps(main("--quick" in sys.argv), indent=1))
