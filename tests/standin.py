"""Small stand-ins obeying the env and controller contracts of docs/design.md (fast, for harness tests).

``ToyEHA-v0``: each actuator is a first-order position loop ``ydot = g u + d``, with the gain ``g``,
the disturbance ``d`` and a reference phase drawn on ``reset(seed=...)`` and replayed from
``info["episode"]``; the load pressure is a made-up function of the state. Registered as
``standin:ToyEHA-v0`` (gymnasium imports this module from the id).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from ehagym.envs import layout
from ehagym.physics.params import EHAParams


class ToyEHAEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, n_actuators: int = 1, episode_length: float = 0.5, dt: float = 0.01,
                 gain_spread: float = 0.3, infeasible_above: float = 10.0, step_delay: float = 0.0,
                 sensors: str = "ideal", randomize: bool = True, payload: float = 1.0):
        self.n_actuators = int(n_actuators)
        self.episode_length = float(episode_length)
        self.dt = float(dt)
        self.gain_spread = float(gain_spread)
        self.infeasible_above = float(infeasible_above)
        self.step_delay = float(step_delay)  # wall-clock sleep per step [s] (to test killing a run)
        if sensors not in ("ideal", "encoder8bit"):
            raise ValueError(f"unknown sensors preset {sensors!r}")
        self.sensors = sensors  # "encoder8bit": measured y quantized to 1 mm
        self.randomize = bool(randomize)
        self.payload = float(payload)
        self.nominal_actuator_params = tuple(EHAParams() for _ in range(self.n_actuators))
        self.k_c1 = 1e-3
        self.x3bar_bounds = (-20e5, 35e5)
        high = layout.obs_high(self.n_actuators)
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.n_actuators,), dtype=np.float32)
        self._ep = None

    def _draw(self):
        r = self.np_random
        n = self.n_actuators
        if not self.randomize:
            return {"gain": [0.05] * n, "dist": [0.002 * self.payload] * n, "phase": [0.0] * n,
                    "difficulty": 0.0}
        return {
            "gain": (0.05 * (1.0 + self.gain_spread * r.uniform(-1, 1, n))).tolist(),
            "dist": (0.01 * r.normal(size=n)).tolist(),
            "phase": r.uniform(0, 2 * np.pi, n).tolist(),
            "difficulty": float(r.uniform(0, 20)),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options and "episode" in options:
            self._ep = dict(options["episode"])
        else:
            self._ep = self._draw()
        self._k = 0
        self._y = np.zeros(self.n_actuators)
        self._u = np.zeros(self.n_actuators)
        return self._obs(), {"episode": dict(self._ep)}

    def _ref(self, t):
        ph = np.asarray(self._ep["phase"])
        w = 2 * np.pi
        a = 0.01
        return (a * np.sin(w * t + ph), a * w * np.cos(w * t + ph))

    def _obs(self):
        t = self._k * self.dt
        yd, yd1 = self._ref(t)
        z = np.zeros(self.n_actuators)
        y = np.round(self._y / 1e-3) * 1e-3 if self.sensors == "encoder8bit" else self._y
        vals = {"y": y, "ydot": z, "p_a": z + 1e6, "p_b": z + 1e6, "x_v": z, "y_d": yd, "yd_1": yd1,
                "yd_2": z, "yd_3": z, "yd_4": z, "e": y - yd, "u_prev": self._u}
        o = layout.encode(vals, self.n_actuators)
        high = layout.obs_high(self.n_actuators)
        return np.clip(o, -high, high).astype(np.float32)

    def step(self, action):
        a = np.asarray(action, dtype=float)
        if self.step_delay:
            time.sleep(self.step_delay)
        assert self.action_space.contains(np.asarray(action, dtype=np.float32)), action
        u = 10.0 * a
        g = np.asarray(self._ep["gain"])
        d = np.asarray(self._ep["dist"])
        self._y = self._y + self.dt * (g * u + d)
        self._u = a
        self._k += 1
        t = self._k * self.dt
        yd, _ = self._ref(t)
        e = self._y - yd
        x3 = 1e6 * (1.0 + 50.0 * self._y + 2.0 * u)
        margin = self.infeasible_above - self._ep["difficulty"]
        info = {
            "true_state": self._y.copy(), "y": self._y.copy(), "y_d": yd, "e": e, "x3bar": x3, "u": u,
            "load_force": np.zeros(self.n_actuators),
            "constraints": {"z1": np.abs(e) - self.k_c1, "x3bar_upper": x3 - self.x3bar_bounds[1],
                            "x3bar_lower": self.x3bar_bounds[0] - x3},
            "feasibility_margin": margin, "reward_terms": {}, "n_clipped_obs": 0,
        }
        truncated = t >= self.episode_length - 1e-9
        return self._obs(), -float(np.sum(e**2)), False, bool(truncated), info


class PController:
    """Trivial proportional controller with the controller protocol (and a log)."""

    def __init__(self, n_actuators: int = 1, kp: float = 200.0):
        self.n = n_actuators
        self.kp = kp
        self._log = []

    def reset(self):
        self._log = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        v = layout.decode(observation, self.n)
        e = v["e"]
        u = -self.kp * e
        self._log.append(e.copy())
        return np.clip(u, -1, 1), state

    def log(self):
        return {"z1": np.array(self._log)}


class FailingController(PController):
    """Raises (``mode="raise"``) or returns NaN (``mode="nan"``) at step 5 if the first y_d > y_d0_above."""

    def __init__(self, n_actuators: int = 1, mode: str = "raise", y_d0_above: float = 0.0):
        super().__init__(n_actuators)
        self.mode = mode
        self.y_d0_above = y_d0_above
        self._first = None

    def reset(self):
        super().reset()
        self._first = None

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        v = layout.decode(observation, self.n)
        if self._first is None:
            self._first = float(v["y_d"][0])
        if len(self._log) == 5 and self._first > self.y_d0_above:
            if self.mode == "raise":
                raise RuntimeError("boom")
            self._log.append(np.zeros(self.n))
            return np.full(self.n, np.nan), state
        return super().predict(observation, state, episode_start, deterministic)


gym.register(id="ToyEHA-v0", entry_point="standin:ToyEHAEnv")
