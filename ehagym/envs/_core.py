"""Batched simulation core shared by the single and the vectorized environments.

:class:`BatchSim` holds ``N`` episodes of one plant (the single env is ``N = 1``). A control
period is one call of the compiled step (:func:`ehagym.envs._kernels.env_step`): physics,
outputs, sensors, observation, constraint values, termination flags and reward terms, written into
arrays; the info dict is then built from views of those arrays (see :meth:`BatchSim.step`). The
plant-specific parts (episode drawing, initial state) live in a :class:`PlantModel` (``eha_env``
and ``arm_env``). Keeping one implementation is what makes the vector env match ``N`` single envs
step for step, bit for bit.

Per-env randomness: each env owns a :class:`numpy.random.Generator` (the single env's
``self.np_random``); everything an episode draws comes from it, in a fixed order (plant, load,
reference, sensor seed).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ehagym.envs import _kernels as kern
from ehagym.envs import layout
from ehagym.envs._stepper import Stepper
from ehagym.physics import jit
from ehagym.physics.params import EHAParams, SpecError
from ehagym.scenario import loads as loads_mod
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
#: Version of the episode record layout. Version 1 wrote the arm's drawn tip load as ``{"kind": ...}``;
#: version 2 writes every load in the one load family's ``{"type": ...}`` form (:func:`upgrade_record`
#: reads version 1).
EPISODE_VERSION = 2
#: Episode records replayed in this process, kept with the episode and initial state they rebuild
#: (the harness replays every seed once per controller and every training plant once per trial;
#: an episode is a pure function of its record, its plant model and the env settings).
REPLAY_CACHE = 4096
_REPLAYS: OrderedDict[tuple[str, str, str], tuple[Episode, NDArray[np.float64]]] = OrderedDict()


def upgrade_record(record: Any) -> Any:
    """An episode record in the layout of :data:`EPISODE_VERSION` (the same episode, the same numbers).

    A version-1 record's ``{"kind": ...}`` tip load becomes the
    :class:`~ehagym.scenario.loads.VectorLoad` it describes
    (:func:`~ehagym.scenario.loads.tip_load_from_v1`). Anything not a record is returned as it is
    (the model's checks name what is wrong).

    Raises
    ------
    ValueError
        On a version this package does not know.
    """
    if not isinstance(record, dict):
        return record
    version = record.get("version", EPISODE_VERSION)
    if version not in (1, EPISODE_VERSION):
        raise ValueError(f"options['episode']['version'] must be 1 or {EPISODE_VERSION}, got {version!r}")
    if version == EPISODE_VERSION:
        return record
    out = {**record, "version": EPISODE_VERSION}
    if isinstance(out.get("load"), dict) and "kind" in out["load"]:
        try:
            out["load"] = loads_mod.tip_load_from_v1(out["load"]).to_dict()
        except ValueError as err:
            raise ValueError(f"options['episode']['load']: {err}") from None
    return out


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
        """Return ``y, ydot, p_a, p_b, x_v`` each ``(N, n_act)`` and ``q`` (joint angles or ``None``).

        The compiled :func:`ehagym.envs._kernels.plant_outputs`, the same the step kernel uses.
        """
        out = kern.plant_outputs(np.ascontiguousarray(x, dtype=float), 0 if self.plant == "eha" else 1,
                                 sensors_mod.mount_table(self.mounts))
        names = ("y", "ydot", "p_a", "p_b", "x_v")
        res: dict[str, Any] = {k: out[:, c] for c, k in enumerate(names)}
        res["q"] = None if self.plant == "eha" else out[:, 5]
        return res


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
        self._max_steps = int(cfg.max_steps)
        fx = getattr(model, "effects", None)
        self.stepper = Stepper(model.plant, self.dt, integ.n_sub, integ.backend, integ.integrator, fx)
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
        self._a_rows = np.zeros((n, na))  # step_rows' actions, scattered to their envs' rows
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
        self._all = np.arange(n, dtype=np.int64)
        self._no_skip = np.zeros(n, dtype=bool)
        self._no_noise = np.zeros((n, 2 * na))
        self._scratch: dict[int, tuple[Array, Array]] = {}  # per batch size: voltages held, refill flags
        self._plant_id = kern.EHA if model.plant == "eha" else (kern.ARM if fx is None else kern.ARM_FX)
        self._mounts = sensors_mod.mount_table(model.mounts)
        self._lo = np.ascontiguousarray(lo, dtype=float)
        self._hi = np.ascontiguousarray(hi, dtype=float)
        self._scale = np.ascontiguousarray(layout.SCALE, dtype=float)
        self._high = np.ascontiguousarray(layout.HIGH, dtype=float)
        self._max_steps = int(cfg.max_steps)
        fx = cfg.effects
        self._ring = np.zeros((n, na, kern.ring_width(fx.actuation_delay, fx.measurement_delay)))
        self._pack()
        #: Threads of the parallel step (``integration.threads``; ``None``: numba's process setting).
        self.threads = integ.threads
        #: Spread the envs over numba's threads (the step kernel's ``prange`` variant; results are
        #: bit for bit those of the serial loop): batches of at least ``jit.PARALLEL_MIN`` envs,
        #: unless ``threads`` is 1 (or, with ``threads`` unset, numba runs on one thread).
        self.parallel = n >= jit.PARALLEL_MIN and self.threads != 1
        self._dirty: set[int] = set()
        self._synced = False

    @property
    def max_steps(self) -> int:
        """Control steps per episode (truncation)."""
        return self._max_steps

    @max_steps.setter
    def max_steps(self, value: int) -> None:
        self._max_steps = int(value)
        self._cst = self._settings()

    # The step kernel takes its inputs packed into a few arrays (each argument of a compiled call
    # costs dispatch time): the stages' settings ``_cst`` (:meth:`_settings`), the per-env stage
    # state ``_st (5, N, n_act)`` whose planes are ``v, half_stroke`` (the constraints' area ratio
    # and half stroke), ``a_prev`` (the action stage) and ``_y_prev, _ydot_prev`` (the termination
    # stage), the delay and hysteresis rings ``_ring`` and the step counters ``_ik (3, N)``: ``k,
    # _ref_k0, _load_k0``. The attributes are views of the packs (always updated in place),
    # re-linked after unpickling.
    _ST = ("v", "half_stroke", "a_prev", "_y_prev", "_ydot_prev")
    _IK = ("k", "_ref_k0", "_load_k0")

    def _pack(self) -> None:
        """(Re)build the packs from the attributes and make the attributes views of them."""
        self._cst = self._settings()
        self._st = np.stack([np.asarray(getattr(self, a), dtype=float) for a in self._ST])
        self._ik = np.stack([np.asarray(getattr(self, a), dtype=np.int64) for a in self._IK])
        for j, a in enumerate(self._ST):
            setattr(self, a, self._st[j])
        for j, a in enumerate(self._IK):
            setattr(self, a, self._ik[j])

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        for a in ("_cst", "_st", "_ik"):
            state.pop(a, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._pack()

    def _settings(self) -> Array:
        """The stages' packed settings (:func:`ehagym.envs._kernels.pack_settings`)."""
        cfg = self.cfg
        w = cfg.reward.weights
        term = cfg.termination
        sc = self.sensors.config
        st = self.stepper
        fx = cfg.effects
        mounts = np.ravel(self._mounts)
        action = np.concatenate([self.u_max, [fx.dead_band, fx.hysteresis, fx.actuation_delay]])
        physics = np.concatenate([[st.dt, st.tol, st.n_sub], mounts])
        sensors = np.concatenate([[float(sc.ideal), float(sc.encoder), sc.encoder_resolution,
                                   float(sc.velocity_filter), self.sensors.alpha, float(sc.pressure_noise),
                                   sc.pressure_noise_std, sc.pressure_resolution, fx.measurement_delay,
                                   st.dt], mounts])
        termination = np.concatenate([[cfg.reward.k_c1, term.end_stop_tolerance, term.impact_speed,
                                       term.cavitation_pressure, float("end_stop" in term.terminate_on),
                                       float("cavitation" in term.terminate_on), self._max_steps],
                                      self._lo, self._hi])
        reward = [w.error_scale, w.tracking, w.action, w.smoothness, w.constraint, w.step_bound,
                  1.0 / self.model.n_actuators, self._max_steps]
        return kern.pack_settings(action, physics, sensors, termination, reward)

    # ---- tables ------------------------------------------------------------------------------
    # Each env's reference and load look-up tables cover _BLOCK control steps from their first
    # step (``_ref_k0``, ``_load_k0``); the step kernel reads them and flags an env whose next step
    # would leave a table, which is then refilled from that step.
    def _refill_at(self, i: int, k0: int) -> None:
        """Refill env ``i``'s reference table from step ``k0``."""
        ep = self.episodes[i]
        assert ep is not None
        t = np.arange(k0, k0 + _BLOCK, dtype=float) * self.dt
        for j in range(self.model.n_actuators):
            self._ref[i, :, :, j] = ep.references[j].evaluate(t).T
        self._ref_k0[i] = k0

    def _refill_load(self, i: int) -> None:
        """Refill env ``i``'s load table from its current step (samples at mid-period, held)."""
        ep = self.episodes[i]
        assert ep is not None
        k0 = int(self.k[i])
        t = (np.arange(k0, k0 + _BLOCK, dtype=float) + 0.5) * self.dt
        self._load[i] = np.asarray(ep.load.evaluate(t), dtype=float).reshape(self.model.n_load, _BLOCK).T
        self._load_k0[i] = k0

    def reference(self, envs: Array, ahead: int = 0) -> Array:
        """Return the reference ``(n, 5, n_act)`` of ``envs`` at their current step plus ``ahead``."""
        k = self.k[envs] + ahead
        off = k - self._ref_k0[envs]
        bad = (off < 0) | (off >= _BLOCK)
        if bad.any():
            for i, kk in zip(envs[bad], k[bad], strict=True):
                self._refill_at(int(i), int(kk))
            off = k - self._ref_k0[envs]
        return self._ref[envs, off]

    # ---- reset -------------------------------------------------------------------------------
    def reset_env(self, i: int, rng: np.random.Generator, options: dict[str, Any]) -> Episode:
        """Start a new episode of env ``i``: drawn from ``rng`` or replayed from ``options['episode']``."""
        cfg = self.cfg
        record = options.get("episode")
        start0 = cfg.plant.start
        start = options.get("start", start0 if record is None else record.get("start", start0))
        if start not in START_MODES:
            raise ValueError(f"options['episode']['start'] must be one of {START_MODES}, got {start!r}")
        cached = None
        if record is not None:
            key = (self._replay_scope(), json.dumps(record, sort_keys=True, default=repr), start)
            cached = _REPLAYS.get(key)
            if cached is None:
                ep = self.model.episode_from_record(upgrade_record(record), cfg)
            else:
                _REPLAYS.move_to_end(key)
                ep = dataclasses.replace(cached[0], record=copy.deepcopy(cached[0].record))
        else:
            ep = self.model.draw_episode(rng, cfg)
        ep.record["start"] = start
        self.episodes[i] = ep
        self._feas[i] = ep.feasibility_margin
        if self._synced:  # the stepper holds every env's plant: replace this one's now
            self.stepper.update_params({i: ep.params})
        else:
            self._dirty.add(i)
        self.k[i] = 0
        self._ref_k0[i] = -(10**12)
        self._load_k0[i] = -(10**12)
        ref0 = self.reference(np.array([i]))[0]
        self._refill_load(i)
        load0 = np.asarray(ep.load.evaluate(np.zeros(1)), dtype=float).reshape(self.model.n_load)
        if cached is not None:
            x0 = cached[1].copy()
        else:
            x0 = self.model.initial_state(ep, ref0, load0, start)
            if x0.shape != (self.model.n_state,) or not np.isfinite(x0).all():
                raise RuntimeError(
                    f"initial state of {self.model.name} is not a finite ({self.model.n_state},) array"
                )
            if record is not None:
                _REPLAYS[key] = (dataclasses.replace(ep, record=copy.deepcopy(ep.record)), x0.copy())
                while len(_REPLAYS) > REPLAY_CACHE:
                    _REPLAYS.popitem(last=False)
        self.x[i] = x0
        self._x0[i] = x0
        self.v[i] = [a.v for a in ep.actuators]
        self.half_stroke[i] = [0.5 * a.stroke for a in ep.actuators]
        out = self.model.outputs(x0[None])
        k_sv = np.array([a.K_sv for a in ep.actuators])
        self.a_prev[i] = np.clip(out["x_v"][0] / (k_sv * self.u_max), -1.0, 1.0)
        # the action stage's hysteresis output and past commands start at the holding command; the
        # sensor stage's ring is primed by its first reading
        self._ring[i] = 0.0
        self._ring[i, :, :1 + self.cfg.effects.actuation_delay] = (self.a_prev[i] * self.u_max)[:, None]
        self._load0[i] = load0
        self._y_prev[i] = out["y"][0]
        self._ydot_prev[i] = out["ydot"][0]
        q = None if out["q"] is None else out["q"][0]
        self.sensors.reset(i, ep.sensor_seed, out["y"][0], out["ydot"][0], q)
        return ep

    def _replay_scope(self) -> str:
        """What a replayed episode depends on besides its record: the plant model and the settings."""
        scope = getattr(self, "_scope", None)
        if scope is None:
            scope = self._scope = f"{self.model.name}:{self.cfg.model_dump_json()}"
        return scope

    def _sync_params(self) -> None:
        """Hand every env's true parameters to the stepper once all have an episode (the first step).

        Later resets replace their env's row at reset (:meth:`reset_env`).
        """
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

    # ---- the compiled step and the info built from its arrays --------------------------------
    def _run(self, mode: int, envs: Array, actions: Array, skip: NDArray[np.bool_]) -> tuple[Any, ...]:
        """One call of the step kernel for ``envs``; returns its output arrays and the inputs of info."""
        na = self.model.n_actuators
        n = len(envs)
        sens = self.sensors
        noise = sens.draw_noise(envs) if sens.config.pressure_noise else self._no_noise
        # what the info dict and the return values expose is fresh every call; the scratch is reused
        x_out = np.empty((n, self.model.n_state))
        obs = np.empty((n, na * layout.N_FIELDS), dtype=np.float32)
        n_clip = np.empty(n, dtype=np.int64)
        vals = np.empty((kern.N_VALS, n, na))
        flags = np.zeros((kern.N_FLAGS, n), dtype=bool)
        rew = np.zeros((kern.N_REW, n))
        load = np.empty((n, self.model.n_load))
        ref = np.empty((n, 5, na))
        scratch = self._scratch.get(n)
        if scratch is None:
            scratch = self._scratch[n] = (np.empty((n, na)), np.zeros(n, dtype=np.int64))
        u_buf, refill = scratch
        P = self.stepper._packed
        if P is None:  # observing before the first step: no physics runs, any array of the type does
            P = np.zeros((1, 1))
        parallel = self.parallel and n >= jit.PARALLEL_MIN
        if parallel and self.threads is None and jit.get_threads() == 1:
            parallel = False  # numba on one thread (a pool worker): the serial loop, no prange cost
        elif parallel and self.threads is not None and jit.get_threads() != self.threads:
            jit.set_threads(self.threads)
        kern.env_step(
            parallel, envs, mode, self._plant_id, self.x, actions, skip, self._x0, self._load, P,
            self._cst, self._st, self._ring, self._ik, self._ref, sens._phase, sens._y_prev, sens._v, noise,
            x_out, u_buf, obs, n_clip, vals, flags, rew, load, ref, refill,
        )
        if mode == kern.STEP and (refill[0] if n == 1 else refill.any()):
            for r in np.flatnonzero(refill):
                i = int(envs[r])
                if refill[r] & 1:
                    self._refill_at(i, int(self.k[i]) + 1)
                if refill[r] & 2:
                    self._refill_load(i)
        if mode == kern.OBSERVE:
            load = self._load0[envs]  # the load at t = 0 (the table holds mid-period samples)
        return obs, x_out, ref, load, n_clip, vals, flags, rew

    def _info(
        self, envs: Array, x: Array, ref: Array, load: Array, n_clip: Array, vals: Array, single: bool = False
    ) -> dict[str, Any]:
        """The info dict of ``envs``: views of the kernel's arrays (fresh every call, never reused).

        ``single``: the info of a batch of one as the single env returns it (what :func:`unbatch`
        gives: ``(n_act,)`` rows and Python scalars), built directly from row 0.
        """
        V = kern
        if single:
            rows = vals[:, 0]
            return {
                "t": float(self.k[0]) * self.dt,
                "true_state": x[0],
                "y": rows[V.V_Y],
                "ydot": rows[V.V_YD],
                "y_d": ref[0, 0],
                "reference": ref[0],
                "e": rows[V.V_E],
                "x3bar": rows[V.V_X3],
                "measured": {
                    "y": rows[V.V_YM], "ydot": rows[V.V_YDM], "p_a": rows[V.V_PAM], "p_b": rows[V.V_PBM],
                },
                "p_a": rows[V.V_PA],
                "p_b": rows[V.V_PB],
                "constraints": {
                    "z1": rows[V.V_Z1],
                    "x3bar_upper": rows[V.V_XU],
                    "x3bar_lower": rows[V.V_XL],
                    "cavitation": rows[V.V_CAV],
                    "end_stop": rows[V.V_STOP],
                },
                "feasibility_margin": float(self._feas[0]),
                "n_clipped_obs": int(n_clip[0]),
                "u": rows[V.V_U],
                "load_force": load[0],
            }
        return {
            "t": self.k[envs] * self.dt,
            "true_state": x,
            "y": vals[V.V_Y],
            "ydot": vals[V.V_YD],
            "y_d": ref[:, 0],
            "reference": ref,
            "e": vals[V.V_E],
            "x3bar": vals[V.V_X3],
            "measured": {
                "y": vals[V.V_YM], "ydot": vals[V.V_YDM], "p_a": vals[V.V_PAM], "p_b": vals[V.V_PBM],
            },
            "p_a": vals[V.V_PA],
            "p_b": vals[V.V_PB],
            "constraints": {
                "z1": vals[V.V_Z1],
                "x3bar_upper": vals[V.V_XU],
                "x3bar_lower": vals[V.V_XL],
                "cavitation": vals[V.V_CAV],
                "end_stop": vals[V.V_STOP],
            },
            "feasibility_margin": self._feas[envs],
            "n_clipped_obs": n_clip,
            "u": vals[V.V_U],
            "load_force": load,
        }

    def observe_reset(self, envs: Array, single: bool = False) -> tuple[Array, dict[str, Any]]:
        """Observation and info right after :meth:`reset_env` of ``envs`` (``single``: as :meth:`_info`)."""
        envs = np.ascontiguousarray(envs, dtype=np.int64)
        obs, x, ref, load, n_clip, vals, _, _ = self._run(kern.OBSERVE, envs, self.a_prev, self._no_skip)
        if single:
            return obs[0], self._info(envs, x, ref, load, n_clip, vals, single=True)
        return obs, self._info(envs, x, ref, load, n_clip, vals)

    def step_rows(self, actions: Array, envs: NDArray[np.int64]) -> tuple[Array, Array, Array, Array]:
        """Advance only the envs ``envs`` by one control period; the others are not integrated.

        ``actions`` ``(len(envs), n_act)`` float64 C-contiguous, one row per env of ``envs`` (distinct,
        int64). Every env of ``envs`` gets the numbers :meth:`step` gives it (the kernel treats each
        env on its own). Returns the step kernel's output arrays for those rows, without building an
        info dict: ``obs (n, n_obs) float32``, ``vals (N_VALS, n, n_act)`` (rows
        :data:`ehagym.envs._kernels.VALS`), ``flags (N_FLAGS, n)`` bool and the observed
        ``reference (n, 5, n_act)``.
        """
        if self._dirty:
            self._sync_params()
        if len(envs) == self.N:
            a_full = actions
        else:
            a_full = self._a_rows  # the kernel reads the action of env e at row e
            a_full[envs] = actions
        obs, x, ref, _load, _n_clip, vals, flags, _rew = self._run(kern.STEP, envs, a_full, self._no_skip)
        if len(envs) == self.N:
            self.x = x
        else:
            self.x[envs] = x
        return obs, vals, flags, ref

    def step(
        self, actions: Array, skip: NDArray[np.bool_] | None = None, single: bool = False
    ) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Advance every env by one control period with normalized actions ``(N, n_act)`` (finite).

        Out-of-range actions are clipped to ``[-1, 1]``. Envs flagged in ``skip`` (the vector
        env's autoreset rows, reset right after) go through the physics call from their episode's
        initial state with the valve closed (cheap and harmless: their results are discarded), so
        a failed state is never integrated again. Returns ``obs (N, n_obs) float32, reward (N,),
        terminated (N,), truncated (N,), info``: a dict of batched arrays, each entry a view of the
        step kernel's output arrays (fresh ones every step, so an info dict stays valid). With
        ``single`` (a batch of one): ``obs (n_obs,), reward, terminated, truncated`` as Python
        scalars and the info of :func:`unbatch`, the same numbers.
        """
        if self._dirty:
            self._sync_params()
        a_in = actions if actions.dtype == np.float64 and actions.flags.c_contiguous else (
            np.ascontiguousarray(actions, dtype=float))
        obs, x, ref, load, n_clip, vals, flags, rew = self._run(
            kern.STEP, self._all, a_in,
            self._no_skip if skip is None else np.ascontiguousarray(skip, dtype=bool),
        )
        self.x = x
        if single:
            term = bool(flags[3, 0])
            if term:
                reason = "non_finite" if flags[0, 0] else "end_stop" if flags[1, 0] else "cavitation"
            else:
                reason = ""
            info = self._info(self._all, x.copy(), ref, load, n_clip, vals, single=True)
            r = rew[:, 0].tolist()
            info["reward_terms"] = {
                "tracking": r[0], "action": r[1], "smoothness": r[2], "constraint": r[3], "termination": r[4],
            }
            info["termination_reason"] = reason
            return obs[0], r[5], term, bool(flags[4, 0]), info
        info = self._info(self._all, x.copy(), ref, load, n_clip, vals)
        terminated = flags[3]
        if terminated.any():
            bad, stop, cav = flags[0], flags[1], flags[2]
            reason = np.where(bad, "non_finite", np.where(stop, "end_stop", np.where(cav, "cavitation", "")))
        else:
            reason = self._no_reason.copy()
        info["reward_terms"] = {
            "tracking": rew[0],
            "action": rew[1],
            "smoothness": rew[2],
            "constraint": rew[3],
            "termination": rew[4],
        }
        info["termination_reason"] = reason
        return obs, rew[5], terminated, flags[4], info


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
