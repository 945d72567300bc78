"""Batched simulation core shared by the single and the vectorized environments.

:class:`BatchSim` holds ``N`` episodes of one plant (the single env is ``N = 1``) and does
everything per batch with arrays: one physics call (:class:`ehagym.envs._stepper.Stepper`) per
control period, sensors, observation, constraint values, reward and termination. The plant-specific
parts (episode drawing, initial state, outputs) live in a :class:`PlantModel` (``eha_env`` and
``arm_env``). Keeping one implementation is what makes the vector env match ``N`` single envs
step for step.

Per-env randomness: each env owns a :class:`numpy.random.Generator` (the single env's
``self.np_random``); everything an episode draws comes from it, in a fixed order (plant, load,
reference, sensor seed).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ehagym.envs import layout
from ehagym.envs._stepper import Stepper
from ehagym.physics.params import EHAParams, SpecError
from ehagym.scenario import references as refs_mod
from ehagym.scenario import sensors as sensors_mod
from ehagym.spec import START_MODES, TERMINATION_REASONS, RewardWeights, ScenarioSpec

__all__ = [
    "BatchSim",
    "Episode",
    "PlantModel",
    "RewardWeights",
    "START_MODES",
    "TERMINATION_REASONS",
]

Array = NDArray[np.float64]

#: Keys accepted by ``reset(options=...)``.
RESET_OPTION_KEYS = ("episode", "start")
#: Control steps of the reference / load look-up tables refilled at a time per env.
_BLOCK = 256
#: Version of the episode record layout.
EPISODE_VERSION = 1


def record_references_and_seed(record: dict[str, Any], n: int) -> tuple[tuple[refs_mod.Reference, ...], int]:
    """The ``n`` references and the sensor seed of an episode record (``options["episode"]``).

    Raises
    ------
    ValueError
        Naming the bad entry of ``options['episode']``.
    """
    refs = record["reference"]
    if not isinstance(refs, list | tuple) or len(refs) != n:
        what = "one reference dict" if n == 1 else f"{n} reference dicts"
        raise ValueError(f"options['episode']['reference'] must be a list of {what}")
    try:
        references = tuple(refs_mod.reference_from_dict(r) for r in refs)
    except ValueError as err:
        raise ValueError(f"options['episode']['reference']: {err}") from None
    seed = record["sensor_seed"]
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"options['episode']['sensor_seed'] must be an int >= 0, got {seed!r}")
    return references, int(seed)


@dataclasses.dataclass
class Episode:
    """A concrete episode: everything drawn at reset, plus its plain-dict record.

    Attributes
    ----------
    record : dict
        The plain, picklable description returned as ``info["episode"]``.
    params : Any
        The true plant parameters (``EHAParams`` or ``ArmPlantParams``).
    actuators : tuple of EHAParams
        The true parameters of each actuator (area ratio, stroke, voltage limit...).
    references : tuple of Reference
        One concrete reference per actuator.
    load : Any
        The concrete load spec (``evaluate(t)`` gives ``(n_load,) + t.shape`` [N]).
    sensor_seed : int
        Seed of the episode's sensor-noise generator.
    feasibility_margin : float
        Smallest distance of the needed load pressure to the Remark-4 bounds [Pa] (> 0 feasible).
    """

    record: dict[str, Any]
    params: Any
    actuators: tuple[EHAParams, ...]
    references: tuple[refs_mod.Reference, ...]
    load: Any
    sensor_seed: int
    feasibility_margin: float


class PlantModel:
    """Plant-specific parts of an environment (implemented in ``eha_env`` and ``arm_env``)."""

    name: str = ""
    plant: str = ""  # "eha" or "arm" (the Stepper's plant)
    n_actuators: int = 1
    n_state: int = 5
    n_load: int = 1

    @property
    def nominal_actuator_params(self) -> tuple[EHAParams, ...]:
        """Nominal Table I actuator models as the paper's controller sees them."""
        raise NotImplementedError

    @property
    def mounts(self) -> tuple[Any, ...]:
        """Joint mount of each actuator (for the encoder model)."""
        raise NotImplementedError

    def draw_episode(self, rng: np.random.Generator, cfg: ScenarioSpec) -> Episode:
        """Draw an episode from ``rng`` (plant, load, reference, sensor seed, in this order)."""
        raise NotImplementedError

    def episode_from_record(self, record: dict[str, Any], cfg: ScenarioSpec) -> Episode:
        """Rebuild the episode of a record produced by :meth:`draw_episode` (bad keys raise)."""
        raise NotImplementedError

    def initial_state(self, ep: Episode, ref0: Array, load0: Array, start: str) -> Array:
        """Return the initial true state ``(n_state,)`` from the reference at ``t = 0`` ``(5, n_act)``."""
        raise NotImplementedError

    def outputs(self, x: Array) -> dict[str, Array]:
        """Return ``y, ydot, p_a, p_b, x_v`` each ``(N, n_act)`` and ``q`` (joint angles or ``None``)."""
        raise NotImplementedError

    def outputs1(self, x: list[float]) -> tuple[list[float], ...]:
        """:meth:`outputs` of one state given as a list: ``y, ydot, p_a, p_b, x_v`` lists, ``q`` or ``None``.

        Must give the same numbers as :meth:`outputs` (the lean single-env step uses it).
        """
        raise NotImplementedError


def parse_reset_options(options: dict[str, Any] | None) -> dict[str, Any]:
    """Validate ``reset(options=...)``; unknown keys or bad values raise :class:`ValueError` naming them."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
    unknown = sorted(set(options) - set(RESET_OPTION_KEYS))
    if unknown:
        raise ValueError(f"reset options: unknown key(s) {unknown}; valid keys are {list(RESET_OPTION_KEYS)}")
    out = dict(options)
    if "start" in out and out["start"] not in START_MODES:
        raise ValueError(f"reset options['start'] must be one of {START_MODES}, got {out['start']!r}")
    if "episode" in out and out["episode"] is not None and not isinstance(out["episode"], dict):
        raise ValueError(
            "reset options['episode'] must be a dict (an info['episode'] record), got "
            f"{type(out['episode']).__name__}"
        )
    return out


def check_record_keys(record: dict[str, Any], required: Sequence[str], optional: Sequence[str] = ()) -> None:
    """Raise :class:`ValueError` naming missing or unknown keys of an episode record."""
    if not isinstance(record, dict):
        raise ValueError(f"options['episode'] must be a dict, got {type(record).__name__}")
    missing = [k for k in required if k not in record]
    unknown = sorted(set(record) - set(required) - set(optional))
    if missing:
        raise ValueError(f"options['episode']: missing key(s) {missing}")
    if unknown:
        raise ValueError(
            f"options['episode']: unknown key(s) {unknown}; valid keys are {list(required) + list(optional)}"
        )


class BatchSim:
    """``N`` episodes of one plant, advanced together (see the module docstring).

    Parameters
    ----------
    model : PlantModel
        The plant.
    n_envs : int
        Batch size.
    cfg : ScenarioSpec
        Settings.
    """

    def __init__(self, model: PlantModel, n_envs: int, cfg: ScenarioSpec) -> None:
        if int(n_envs) != n_envs or n_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {n_envs!r}")
        self.model = model
        self.cfg = cfg
        self.N = n = int(n_envs)
        na = model.n_actuators
        integ = cfg.integration
        self.dt = integ.control_period
        self.max_steps = cfg.max_steps
        self.stepper = Stepper(model.plant, self.dt, integ.n_sub, integ.backend, integ.integrator)
        self.sensors = sensors_mod.SensorBank(cfg.sensors, n, na, self.dt, model.mounts)
        nominal = model.nominal_actuator_params
        self.u_max = np.array([p.u_max for p in nominal])
        margin = cfg.reward.x3bar_margin
        lo = np.array([p.x3bar_bounds[0] for p in nominal]) + margin
        hi = np.array([p.x3bar_bounds[1] for p in nominal]) - margin
        if np.any(lo >= hi):
            raise SpecError(f"reward.x3bar_margin = {margin} Pa leaves no room inside Remark 4's bounds")
        self.x3bar_lo, self.x3bar_hi = lo, hi
        self.high = layout.HIGH
        self.scale = layout.SCALE
        # per-env state
        self.x = np.zeros((n, model.n_state))
        self.k = np.zeros(n, dtype=np.int64)
        self.a_prev = np.zeros((n, na))
        self.episodes: list[Episode | None] = [None] * n
        self.v = np.ones((n, na))  # true area ratio per env/actuator
        self.half_stroke = np.ones((n, na))
        self._ref = np.zeros((n, _BLOCK, 5, na))
        self._ref_k0 = np.full(n, -(10**12), dtype=np.int64)
        self._load = np.zeros((n, _BLOCK, model.n_load))
        self._load_k0 = np.full(n, -(10**12), dtype=np.int64)
        self._load0 = np.zeros((n, model.n_load))
        self._x0 = np.zeros((n, model.n_state))
        self._y_prev = np.zeros((n, na))
        self._ydot_prev = np.zeros((n, na))
        self._no_reason = np.full(n, "", dtype="<U10")
        self._feas = np.zeros(n)  # feasibility margin of each env's episode
        self._env0 = np.array([0])
        self._ideal = self.sensors.config.ideal
        #: Use the lean single-env step (:meth:`step_single`); ``False`` forces the batched path.
        self.lean = True
        self._lean_consts = (
            self.u_max.tolist(),
            layout.SCALE.tolist(),
            layout.HIGH.tolist(),
            lo.tolist(),
            hi.tolist(),
        )
        self._inv_n = 1.0 / na
        self._term_stop = "end_stop" in cfg.termination.terminate_on
        self._term_cav = "cavitation" in cfg.termination.terminate_on
        self._dirty: set[int] = set()
        self._synced = False

    # ---- tables ------------------------------------------------------------------------------
    def _refill(self, envs: Array, kind: str) -> None:
        na = self.model.n_actuators
        for i in envs:
            i = int(i)
            ep = self.episodes[i]
            assert ep is not None
            k0 = int(self.k[i])
            steps = np.arange(k0, k0 + _BLOCK, dtype=float)
            if kind == "ref":
                t = steps * self.dt
                for j in range(na):
                    self._ref[i, :, :, j] = ep.references[j].evaluate(t).T
                self._ref_k0[i] = k0
            else:
                t = (steps + 0.5) * self.dt  # the load is sampled at mid-period and held
                self._load[i] = (
                    np.asarray(ep.load.evaluate(t), dtype=float).reshape(self.model.n_load, _BLOCK).T
                )
                self._load_k0[i] = k0

    def reference(self, envs: Array) -> Array:
        """Return the reference ``(n, 5, n_act)`` of ``envs`` at their current step."""
        off = self.k[envs] - self._ref_k0[envs]
        bad = (off < 0) | (off >= _BLOCK)
        if bad.any():
            self._refill(envs[bad], "ref")
            off = self.k[envs] - self._ref_k0[envs]
        return self._ref[envs, off]

    def load(self, envs: Array) -> Array:
        """External load ``(n, n_load)`` [N] held over the coming control period of ``envs``."""
        off = self.k[envs] - self._load_k0[envs]
        bad = (off < 0) | (off >= _BLOCK)
        if bad.any():
            self._refill(envs[bad], "load")
            off = self.k[envs] - self._load_k0[envs]
        return self._load[envs, off]

    # ---- reset -------------------------------------------------------------------------------
    def reset_env(self, i: int, rng: np.random.Generator, options: dict[str, Any]) -> Episode:
        """Start a new episode of env ``i``: drawn from ``rng`` or replayed from ``options['episode']``."""
        cfg = self.cfg
        record = options.get("episode")
        start0 = cfg.plant.start
        start = options.get("start", start0 if record is None else record.get("start", start0))
        if start not in START_MODES:
            raise ValueError(f"options['episode']['start'] must be one of {START_MODES}, got {start!r}")
        if record is not None:
            ep = self.model.episode_from_record(record, cfg)
        else:
            ep = self.model.draw_episode(rng, cfg)
        ep.record["start"] = start
        self.episodes[i] = ep
        self._feas[i] = ep.feasibility_margin
        self._dirty.add(i)
        self.stepper.reset_envs([i])
        self.k[i] = 0
        self._ref_k0[i] = -(10**12)
        self._load_k0[i] = -(10**12)
        ref0 = self.reference(np.array([i]))[0]
        load0 = np.asarray(ep.load.evaluate(np.zeros(1)), dtype=float).reshape(self.model.n_load)
        x0 = self.model.initial_state(ep, ref0, load0, start)
        if x0.shape != (self.model.n_state,) or not np.isfinite(x0).all():
            raise RuntimeError(
                f"initial state of {self.model.name} is not a finite ({self.model.n_state},) array"
            )
        self.x[i] = x0
        self._x0[i] = x0
        self.v[i] = [a.v for a in ep.actuators]
        self.half_stroke[i] = [0.5 * a.stroke for a in ep.actuators]
        out = self.model.outputs(x0[None])
        k_sv = np.array([a.K_sv for a in ep.actuators])
        self.a_prev[i] = np.clip(out["x_v"][0] / (k_sv * self.u_max), -1.0, 1.0)
        self._load0[i] = load0
        self._y_prev[i] = out["y"][0]
        self._ydot_prev[i] = out["ydot"][0]
        q = None if out["q"] is None else out["q"][0]
        self.sensors.reset(i, ep.sensor_seed, out["y"][0], out["ydot"][0], q)
        return ep

    def _sync_params(self) -> None:
        """Hand the per-env true parameters of newly reset envs to the stepper (one refresh)."""
        if not self._dirty:
            return
        if any(ep is None for ep in self.episodes):
            raise RuntimeError("call reset() before step()")
        if self._synced:
            self.stepper.update_params({i: self.episodes[i].params for i in self._dirty})
        else:
            self.stepper.set_params([ep.params for ep in self.episodes])
            self._synced = True
        self._dirty.clear()

    # ---- observation and info ----------------------------------------------------------------
    def _observe(self, envs: Array, advance: bool) -> tuple[Array, dict[str, Any], dict[str, Array]]:
        """Observation ``(n, n_obs)`` float32, the info arrays and the true outputs of ``envs``."""
        x = self.x[envs]
        out = self.model.outputs(x)
        ref = self.reference(envs)  # (n, 5, na)
        meas = self.sensors.measure(out["y"], out["ydot"], out["p_a"], out["p_b"], out["q"], envs, advance)
        y_d = ref[:, 0]
        raw = np.empty((len(envs), self.model.n_actuators, layout.N_FIELDS))
        raw[..., 0] = meas["y"]
        raw[..., 1] = meas["ydot"]
        raw[..., 2] = meas["p_a"]
        raw[..., 3] = meas["p_b"]
        raw[..., 4] = out["x_v"]
        raw[..., 5:10] = np.moveaxis(ref, 1, 2)
        raw[..., 10] = meas["y"] - y_d
        raw[..., 11] = self.a_prev[envs]
        raw /= self.scale
        n_clip = np.count_nonzero((np.abs(raw) > self.high).reshape(len(envs), -1), axis=1)
        np.minimum(np.maximum(raw, -self.high, out=raw), self.high, out=raw)
        obs = raw.reshape(len(envs), -1).astype(np.float32)
        e = out["y"] - y_d
        x3bar = out["p_a"] - self.v[envs] * out["p_b"]
        info: dict[str, Any] = {
            "t": self.k[envs] * self.dt,
            "true_state": x.copy(),
            "y": out["y"],
            "ydot": out["ydot"],
            "y_d": y_d.copy(),
            "reference": np.ascontiguousarray(ref.copy()),
            "e": e,
            "x3bar": x3bar,
            "measured": meas,
            "p_a": out["p_a"],
            "p_b": out["p_b"],
            "constraints": {
                "z1": np.abs(e) - self.cfg.reward.k_c1,
                "x3bar_upper": x3bar - self.x3bar_hi,
                "x3bar_lower": self.x3bar_lo - x3bar,
                "cavitation": self.cfg.termination.cavitation_pressure - np.minimum(out["p_a"], out["p_b"]),
                "end_stop": np.abs(out["y"]) - self.half_stroke[envs],
            },
            "feasibility_margin": self._feas[envs],
            "n_clipped_obs": n_clip,
        }
        return obs, info, out

    def observe_reset(self, envs: Array) -> tuple[Array, dict[str, Any]]:
        """Observation and info right after :meth:`reset_env` of ``envs``."""
        obs, info, _ = self._observe(envs, advance=False)
        info["u"] = self.a_prev[envs] * self.u_max
        info["load_force"] = self._load0[envs].copy()
        return obs, info

    # ---- step --------------------------------------------------------------------------------
    def step(
        self, actions: Array, skip: NDArray[np.bool_] | None = None
    ) -> tuple[Array, Array, Array, Array, dict[str, Any]]:
        """Advance every env by one control period with normalized actions ``(N, n_act)`` (finite).

        Out-of-range actions are clipped to ``[-1, 1]``. Envs flagged in ``skip`` (the vector
        env's autoreset rows, reset right after) go through the physics call from their episode's
        initial state with the valve closed (cheap and harmless: their results are discarded), so
        a failed state is never integrated again. Returns ``obs (N, n_obs) float32, reward (N,),
        terminated (N,), truncated (N,), info`` (a dict of batched arrays).
        """
        self._sync_params()
        cfg = self.cfg
        term = cfg.termination
        envs = np.arange(self.N)
        a = np.minimum(np.maximum(actions, -1.0), 1.0)  # np.clip for finite actions, without its dispatch
        u = a * self.u_max
        load = self.load(envs)
        x_old = self.x
        if skip is not None and skip.any():
            idx = np.flatnonzero(skip)
            x_in = x_old.copy()
            x_in[idx] = self._x0[idx]
            u = u.copy()
            u[idx] = 0.0
            self.stepper.reset_envs(idx)
            x_new = self.stepper.step(x_in, u, load)
        else:
            x_new = self.stepper.step(x_old, u, load)
        bad = ~np.isfinite(x_new).all(axis=1)
        if bad.any():  # keep the last finite state; the episode ends
            x_new = np.where(bad[:, None], x_old, x_new)
        self.x = x_new
        self.k += 1
        a_prev = self.a_prev
        self.a_prev = a
        obs, info, out = self._observe(envs, advance=True)
        # termination: end-stop impact, cavitation (each if in terminate_on), non-finite state
        # (an impact lasts about a millisecond: besides the penetration and the speed at the sample,
        # the speed towards the stop just before the contact began counts)
        pen = np.abs(out["y"]) - self.half_stroke
        into = np.sign(out["y"]) * out["ydot"]
        into_prev = np.sign(out["y"]) * self._ydot_prev
        entered = (pen > 0.0) & (np.abs(self._y_prev) <= self.half_stroke)
        stop = (
            (pen > term.end_stop_tolerance)
            | ((pen > 0.0) & (into > term.impact_speed))
            | (entered & (into_prev > term.impact_speed))
        ).any(axis=1)
        self._y_prev = out["y"].copy()
        self._ydot_prev = out["ydot"].copy()
        cav = (np.minimum(out["p_a"], out["p_b"]) < term.cavitation_pressure).any(axis=1)
        if not self._term_stop:
            stop = np.zeros_like(stop)
        if not self._term_cav:
            cav = np.zeros_like(cav)
        terminated = bad | stop | cav
        truncated = self.k >= self.max_steps
        if terminated.any():
            reason = np.where(bad, "non_finite", np.where(stop, "end_stop", np.where(cav, "cavitation", "")))
        else:
            reason = self._no_reason.copy()
        # reward (each term bounded by its weight, except the termination term); sum / n_act is the mean
        w = cfg.reward.weights
        c = info["constraints"]
        inv_n = self._inv_n
        n_viol = (c["z1"] > 0.0).astype(float) + (c["x3bar_upper"] > 0.0) + (c["x3bar_lower"] > 0.0)
        r_track = -w.tracking * (np.minimum(np.abs(info["e"]) / w.error_scale, 1.0).sum(axis=1) * inv_n)
        r_action = -w.action * ((a * a).sum(axis=1) * inv_n)
        da = 0.5 * (a - a_prev)
        r_smooth = -w.smoothness * ((da * da).sum(axis=1) * inv_n)
        r_constraint = -w.constraint * (n_viol.sum(axis=1) * (inv_n / 3.0))
        remaining = np.maximum(self.max_steps - self.k, 0)
        r_term = np.where(terminated, -w.step_bound * remaining, 0.0)
        reward = r_track + r_action + r_smooth + r_constraint + r_term
        info["u"] = u
        info["load_force"] = load.copy()
        info["reward_terms"] = {
            "tracking": r_track,
            "action": r_action,
            "smoothness": r_smooth,
            "constraint": r_constraint,
            "termination": r_term,
        }
        info["termination_reason"] = reason
        return obs, reward, terminated, truncated, info


    # ---- lean single-env step ---------------------------------------------------------------
    def step_single(self, action: Array) -> tuple[Array, float, bool, bool, dict[str, Any]]:
        """One control period of a batch of one with the action ``(n_act,)`` (finite).

        The same arithmetic as :meth:`step` followed by :func:`unbatch` (the same numbers, bit for
        bit, and the same info entries and types), done on Python floats and 1-D arrays instead of
        ``(1, ...)`` batch arrays: a single env's step is dominated by per-call overhead, not by
        arithmetic. Returns ``obs (n_obs,) float32, reward, terminated, truncated, info``.
        """
        if self.N != 1:
            raise ValueError("step_single needs a batch of one env")
        if self._dirty:
            self._sync_params()
        cfg = self.cfg
        model = self.model
        na = model.n_actuators
        u_max, scale, high, lo, hi = self._lean_consts
        n_fields = layout.N_FIELDS
        al = [min(max(v, -1.0), 1.0) for v in action.tolist()]
        ul = [al[j] * u_max[j] for j in range(na)]
        a = np.array([al])
        k = int(self.k[0])
        off = k - int(self._load_k0[0])
        if off < 0 or off >= _BLOCK:
            self._refill(self._env0, "load")
            off = k - int(self._load_k0[0])
        load = self._load[0, off].copy()
        x_old = self.x
        x_new = self.stepper.step_single(x_old[0], np.array(ul), load)
        xl = x_new.tolist()
        bad = not all(map(math.isfinite, xl))
        if bad:  # keep the last finite state; the episode ends
            x_new = x_old[0].copy()
            xl = x_new.tolist()
        self.x = x_new.reshape(1, -1)
        k += 1
        self.k[0] = k
        a_prev = self.a_prev[0].tolist()
        self.a_prev = a
        # observation (as _observe)
        y, yd, pa, pb, xv, q = model.outputs1(xl)
        off = k - int(self._ref_k0[0])
        if off < 0 or off >= _BLOCK:
            self._refill(self._env0, "ref")
            off = k - int(self._ref_k0[0])
        ref = self._ref[0, off].copy()  # (5, na)
        rl = ref.tolist()
        y_d = rl[0]
        if self._ideal:
            ym, ydm, pam, pbm = y, yd, pa, pb
        else:
            m = self.sensors.measure(
                np.array([y]), np.array([yd]), np.array([pa]), np.array([pb]),
                None if q is None else np.array([q]), self._env0, True,
            )
            ym, ydm, pam, pbm = (m[name][0].tolist() for name in ("y", "ydot", "p_a", "p_b"))
        # one pass over the actuators: observation, constraint values, termination flags and the
        # reward sums (left to right from the first actuator, like numpy's sum of a short row)
        v = self.v[0].tolist()
        hs = self.half_stroke[0].tolist()
        y_prev = self._y_prev[0].tolist()
        yd_prev = self._ydot_prev[0].tolist()
        w = cfg.reward.weights
        k_c1, es = cfg.reward.k_c1, w.error_scale
        term = cfg.termination
        tol_stop, v_imp, p_cav = term.end_stop_tolerance, term.impact_speed, term.cavitation_pressure
        r0, r1, r2, r3, r4 = rl
        vals: list[float] = []
        e: list[float] = []
        x3bar: list[float] = []
        z1: list[float] = []
        xu: list[float] = []
        xlo: list[float] = []
        n_clip = 0
        stop = cav = False
        s_trk = s_aa = s_dd = s_viol = 0.0
        for j in range(na):
            yj, ydj, paj, pbj, aj = y[j], yd[j], pa[j], pb[j], al[j]
            ymj = ym[j]
            row = (ymj, ydm[j], pam[j], pbm[j], xv[j], r0[j], r1[j], r2[j], r3[j], r4[j], ymj - y_d[j], aj)
            for f in range(n_fields):
                r = row[f] / scale[f]
                h = high[f]
                if r > h:
                    r = h
                    n_clip += 1
                elif r < -h:
                    r = -h
                    n_clip += 1
                vals.append(r)
            ej = yj - y_d[j]
            xb = paj - v[j] * pbj
            zj = abs(ej) - k_c1
            uj = xb - hi[j]
            lj = lo[j] - xb
            e.append(ej)
            x3bar.append(xb)
            z1.append(zj)
            xu.append(uj)
            xlo.append(lj)
            # termination (as step)
            sg = (yj > 0.0) - (yj < 0.0)
            pen = abs(yj) - hs[j]
            if (
                pen > tol_stop
                or (pen > 0.0 and sg * ydj > v_imp)
                or (pen > 0.0 and abs(y_prev[j]) <= hs[j] and sg * yd_prev[j] > v_imp)
            ):
                stop = True
            if min(paj, pbj) < p_cav:
                cav = True
            # reward terms
            t_trk = min(abs(ej) / es, 1.0)
            t_aa = aj * aj
            dj = 0.5 * (aj - a_prev[j])
            t_dd = dj * dj
            t_viol = float(zj > 0.0) + (uj > 0.0) + (lj > 0.0)
            if j == 0:
                s_trk, s_aa, s_dd, s_viol = t_trk, t_aa, t_dd, t_viol
            else:
                s_trk, s_aa, s_dd, s_viol = s_trk + t_trk, s_aa + t_aa, s_dd + t_dd, s_viol + t_viol
        obs = np.array(vals, dtype=np.float32)
        self._y_prev[0] = y
        self._ydot_prev[0] = yd
        stop = stop and self._term_stop
        cav = cav and self._term_cav
        terminated = bad or stop or cav
        truncated = k >= self.max_steps
        reason = "non_finite" if bad else "end_stop" if stop else "cavitation" if cav else ""
        inv_n = self._inv_n
        r_track = -w.tracking * (s_trk * inv_n)
        r_action = -w.action * (s_aa * inv_n)
        r_smooth = -w.smoothness * (s_dd * inv_n)
        r_constraint = -w.constraint * (s_viol * (inv_n / 3.0))
        r_term = -w.step_bound * max(self.max_steps - k, 0) if terminated else 0.0
        reward = r_track + r_action + r_smooth + r_constraint + r_term
        # the per-actuator info entries: rows of one array (one allocation instead of twelve)
        cav_c = [p_cav - min(pa[j], pb[j]) for j in range(na)]
        stop_c = [abs(y[j]) - hs[j] for j in range(na)]
        b = np.array([y, yd, e, x3bar, ym, ydm, pam, pbm, z1, xu, xlo, ul, pa, pb, cav_c, stop_c])
        info: dict[str, Any] = {
            "t": k * self.dt,
            "true_state": x_new.copy(),
            "y": b[0],
            "ydot": b[1],
            "y_d": ref[0].copy(),
            "reference": ref,
            "e": b[2],
            "x3bar": b[3],
            "measured": {"y": b[4], "ydot": b[5], "p_a": b[6], "p_b": b[7]},
            "p_a": b[12],
            "p_b": b[13],
            "constraints": {
                "z1": b[8], "x3bar_upper": b[9], "x3bar_lower": b[10], "cavitation": b[14], "end_stop": b[15],
            },
            "feasibility_margin": float(self._feas[0]),
            "n_clipped_obs": n_clip,
            "u": b[11],
            "load_force": load,
            "reward_terms": {
                "tracking": r_track,
                "action": r_action,
                "smoothness": r_smooth,
                "constraint": r_constraint,
                "termination": r_term,
            },
            "termination_reason": reason,
        }
        return obs, reward, terminated, truncated, info


def unbatch(info: dict[str, Any], i: int = 0) -> dict[str, Any]:
    """Row ``i`` of a batched info dict (nested dicts too); 0-d rows become Python scalars."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if type(v) is dict:
            out[k] = unbatch(v, i)
        elif type(v) is np.ndarray and v.ndim == 1 and v.dtype != object:
            out[k] = v[i].item()  # float, int, bool or str
        else:
            out[k] = v[i]
    return out
