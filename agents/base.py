"""Controller interface, per-actuator wrapping, config loading and the controller registry.

Every analytic controller is a law for **one** actuator (:class:`ActuatorController`: its
constants and initial state from the config and the nominal parameters, and a compiled kernel,
:mod:`agents.kernels`) that gets the measured signals of its actuator in SI and returns a valve
voltage [V]. :class:`MultiActuatorController` runs it for every actuator of every env of a batch
in one kernel call behind the SB3 ``PolicyPredictor`` shape (:class:`Controller`), decoding the
flat observation of :mod:`ehagym.envs.layout`, and returns the normalized action ``u / u_max`` in
``[-1, 1]``.

Controllers read only measurements (positions, velocities, chamber pressures, spool position,
the reference and its derivatives) and the *nominal* actuator parameters; never the true plant.

>>> from ehagym.physics.params import EHAParams
>>> ctrl = build_controller("pi", [EHAParams()], dt=1e-3)
>>> import numpy as np
>>> from ehagym.envs import layout
>>> obs = np.zeros(layout.N_FIELDS); obs[layout.index("y_d")] = 1e-3 / 0.02
>>> action, _ = ctrl.predict(obs)
>>> round(float(action[0]) * 10.0, 6)  # u = k_p * 1 mm = 0.1 V (+ k_i * 1 mm * dt)
0.100015
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
from collections.abc import Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from ehagym.configs import ROOT as CONFIG_ROOT
from numpy.typing import NDArray

from ehagym.envs import layout
from ehagym.physics.coupled import reflected_masses as arm_reflected_masses
from ehagym.physics.params import CONFIG, EHAParams, ParameterError, load_yaml, params_from_dict
from ehagym.registry import Controller, ControllerScheme

__all__ = [
    "CONFIG_DIR",
    "CONFIG_SCHEME",
    "CONTROLLERS",
    "REGISTRY",
    "RegistryEntry",
    "CONFIG_CFG",
    "ActuatorController",
    "Controller",
    "Meas",
    "MultiActuatorController",
    "arm_reflected_masses",
    "build_controller",
    "controller_names",
    "load_config",
    "load_configured",
    "make_controller",
    "resolve_config_file",
]

#: The shipped default controller configs (``configs/controllers/`` in the repository).
CONFIG_DIR = CONFIG_ROOT / "controllers"

#: pydantic config of every controller-config dataclass: the package's one settings config.
CONFIG_CFG = CONFIG

# Indices of the per-actuator measurement list (the fields of ehagym.envs.layout, in SI).
Y, YDOT, P_A, P_B, X_V, Y_D, YD1, YD2, YD3, YD4, E, U_PREV = range(layout.N_FIELDS)
Meas = list[float]


class ActuatorController:
    """Base class of a single-actuator analytic controller: its setup and its compiled law.

    A subclass builds, from its config and the nominal parameters, the law's constants
    (:meth:`constants`) and initial state (:meth:`initial_state`), and names its compiled kernel
    (:attr:`kernel`, see :mod:`agents.kernels`); :class:`MultiActuatorController` runs that kernel
    for every actuator of every env of a batch in one call.

    Parameters
    ----------
    params : EHAParams
        Nominal parameters of this actuator (what the controller believes; never the truth).
    dt : float
        Control period [s] (the env's ``dt``); the input is held over it.
    config : object
        The controller's validated config dataclass.
    k_c1 : float or None
        Position-error barrier [m] configured by the env (None: use the config's).
    x3bar_bounds : tuple of float or None
        Load-pressure bounds ``(lo, hi)`` [Pa] configured by the env (None: Remark 4 of ``params``).
    log_signals : bool
        Record the internal signals every step (see :meth:`MultiActuatorController.log`).
    """

    #: names of the internal signals recorded each step
    signals: tuple[str, ...] = ()
    #: the compiled law (signature in :mod:`agents.kernels`)
    kernel: Any = None

    def __init__(
        self,
        params: EHAParams,
        dt: float,
        config: Any,
        k_c1: float | None = None,
        x3bar_bounds: tuple[float, float] | None = None,
        log_signals: bool = True,
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"control period dt must be > 0 s, got {dt}")
        self.params = params
        self.dt = float(dt)
        self.config = config
        self.k_c1_env = None if k_c1 is None else float(k_c1)
        self.x3bar_bounds = (
            tuple(float(b) for b in x3bar_bounds) if x3bar_bounds is not None else params.x3bar_bounds
        )
        self.log_signals = log_signals

    def constants(self) -> NDArray[np.float64]:
        """The law's constants ``(n_p,)`` (the kernel's ``P`` row of this actuator)."""
        raise NotImplementedError

    def initial_state(self) -> NDArray[np.float64]:
        """The law's state at the start of an episode ``(n_s,)`` (the kernel's ``S0`` row)."""
        raise NotImplementedError

    def _units(self) -> dict[str, float]:
        """Factors from the controller's units to SI of the logged signals (default: all 1)."""
        return {}


class MultiActuatorController:
    """One compiled law for every actuator behind the :class:`Controller` protocol.

    ``predict`` accepts one flat observation ``(n_actuators * N_FIELDS,)`` or a batch
    ``(n_envs, n_actuators * N_FIELDS)`` and runs the law's kernel once for all of them; each env
    of a batch has its own law state (created on first use), and ``episode_start[i]`` resets env
    ``i``'s. The action is ``u / u_max`` clipped to ``[-1, 1]``, float32, of the observation's
    batch shape.
    """

    def __init__(self, actuators: Sequence[ActuatorController], name: str = "") -> None:
        acts = list(actuators)
        if not acts:
            raise ValueError("a controller needs at least one actuator")
        cls = type(acts[0])
        if any(type(a) is not cls for a in acts) or cls.kernel is None:
            raise ValueError("every actuator of a controller must use the same compiled law")
        self.name = name
        self._acts = acts
        self.n_actuators = len(acts)
        self._kernel = cls.kernel
        # the law's constants and initial state of one env (n_actuators rows), and their per-env
        # copies (the kernel's P and S0, one block per env, grown with the batch)
        self._P1 = np.ascontiguousarray(np.stack([np.asarray(a.constants(), dtype=np.float64) for a in acts]))
        self._S01 = np.ascontiguousarray(np.stack([np.asarray(a.initial_state(), dtype=np.float64)
                                                   for a in acts]))
        self._P = self._P1[None].copy()
        self._S0 = self._S01[None].copy()
        self._S = self._S0.copy()
        self.signals = cls.signals
        nsig = len(cls.signals)
        self._units_f = np.array([[a._units().get(k, 1.0) for k in cls.signals] for a in acts],
                                 dtype=np.float64).reshape(self.n_actuators, nsig)
        self._log = bool(acts[0].log_signals)
        self._rows: list[NDArray[np.float64]] = []
        self._width = self.n_actuators * layout.N_FIELDS
        self._out1 = np.empty((1, self.n_actuators), dtype=np.float32)
        self._sig1 = np.empty((1, self.n_actuators, nsig), dtype=np.float64)
        self._env0 = np.zeros(1, dtype=np.int64)
        self._nostart = np.zeros(1, dtype=np.bool_)

    @classmethod
    def concat(cls, controllers: Sequence[MultiActuatorController],
               counts: Sequence[int]) -> MultiActuatorController:
        """One controller driving ``counts[0]`` envs of ``controllers[0]``, then ``counts[1]`` of the next...

        The laws must share one compiled kernel and actuator count; each env keeps its own
        controller's constants and initial state (the kernel's per-env ``P`` and ``S0``), so one
        kernel call advances envs of different gains (e.g. the trials of a tuning batch) and every
        env gets the numbers its own controller gives it. Logging is off (the batched episode loop
        records the signals of every env itself, :meth:`act_rows`).
        """
        ctrls = list(controllers)
        if not ctrls or len(ctrls) != len(counts) or any(int(c) < 1 for c in counts):
            raise ValueError("concat needs one positive env count per controller")
        first = ctrls[0]
        for c in ctrls[1:]:
            if (c._kernel is not first._kernel or c._P1.shape != first._P1.shape
                    or c._S01.shape != first._S01.shape or c.signals != first.signals):
                raise ValueError("controllers concatenated into one batch must share their compiled law")
        out = copy.copy(first)
        reps = [int(n) for n in counts]
        out._P = np.ascontiguousarray(np.concatenate([np.broadcast_to(c._P1, (n,) + c._P1.shape)
                                                      for c, n in zip(ctrls, reps, strict=True)]))
        out._S0 = np.ascontiguousarray(np.concatenate([np.broadcast_to(c._S01, (n,) + c._S01.shape)
                                                       for c, n in zip(ctrls, reps, strict=True)]))
        out._S = out._S0.copy()
        out._P1, out._S01 = out._P[0].copy(), out._S0[0].copy()
        out._fixed = True
        out._log = False
        out._rows = []
        return out

    @property
    def actuators(self) -> list[ActuatorController]:
        """The per-actuator setups (parameters and config)."""
        return self._acts

    def reset(self) -> None:
        """Reset the law state of every env and clear the log."""
        self._S[:] = self._S0
        self._rows = []

    def _grow(self, n: int) -> None:
        have = self._S.shape[0]
        if n > have:
            if getattr(self, "_fixed", False):
                raise ValueError(f"this batch controller drives {have} envs; got env index {n - 1}")
            extra = (n - have,)
            self._P = np.ascontiguousarray(
                np.concatenate([self._P, np.broadcast_to(self._P1, extra + self._P1.shape)]))
            self._S0 = np.ascontiguousarray(
                np.concatenate([self._S0, np.broadcast_to(self._S01, extra + self._S01.shape)]))
            self._S = np.ascontiguousarray(np.concatenate([self._S, self._S0[have:]]))

    def _run(self, obs: NDArray, envs: NDArray[np.int64], starts: NDArray[np.bool_],
             out: NDArray[np.float32], sig: NDArray[np.float64]) -> None:
        self._kernel(obs, envs, starts, self._P, self._S, self._S0, out, sig)
        if self._log:
            hit = np.flatnonzero(envs == 0)
            if len(hit):
                r = int(hit[0])
                if starts[r]:
                    self._rows = []
                self._rows.append(sig[r].copy())

    def act_rows(self, obs: NDArray, envs: NDArray[np.int64], starts: NDArray[np.bool_],
                 out: NDArray[np.float32], sig: NDArray[np.float64]) -> None:
        """One kernel call for the rows ``envs``: actions into ``out`` ``(k, n_act)``, signals into ``sig``.

        The batched episode loop's call: ``obs`` ``(k, width)`` float32 C-contiguous, ``envs``
        int64 and ``starts`` bool ``(k,)``, no checks and no log (the loop records ``sig`` itself).
        """
        self._kernel(obs, envs, starts, self._P, self._S, self._S0, out, sig)

    @property
    def kernel(self) -> Any:
        """The compiled law (controllers of one kernel can share a batch, :meth:`concat`)."""
        return self._kernel

    @property
    def signal_units(self) -> NDArray[np.float64]:
        """Factors from the kernel's signals to SI, ``(n_actuators, n_signals)`` (as :meth:`log` applies)."""
        return self._units_f

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Return ``(action, state)``; ``state`` is passed through (the law state is kept here)."""
        if (episode_start is None and type(observation) is np.ndarray and observation.ndim == 1
                and observation.shape[0] == self._width):  # one env
            self._kernel(observation.reshape(1, self._width), self._env0, self._nostart, self._P, self._S,
                         self._S0, self._out1, self._sig1)
            if self._log:
                self._rows.append(self._sig1[0].copy())
            return self._out1[0].copy(), state
        obs = np.asarray(observation)
        if obs.dtype != np.float32:
            obs = obs.astype(np.float64)
        if obs.shape[-1] != self._width or obs.ndim > 2:
            raise ValueError(
                f"observation of shape {obs.shape} does not fit {self.n_actuators} actuator(s) "
                f"x {layout.N_FIELDS} fields (expected (..., {self._width}) with at most one batch axis)"
            )
        rows = np.ascontiguousarray(obs.reshape(-1, self._width))
        n = rows.shape[0]
        starts = (np.zeros(n, dtype=np.bool_) if episode_start is None
                  else np.ascontiguousarray(np.asarray(episode_start, dtype=np.bool_).reshape(n)))
        self._grow(n)
        out = np.empty((n, self.n_actuators), dtype=np.float32)
        sig = np.empty((n, self.n_actuators, len(self.signals)), dtype=np.float64)
        self._run(rows, np.arange(n, dtype=np.int64), starts, out, sig)
        return (out.reshape(self.n_actuators) if obs.ndim == 1 else out), state

    def predict_rows(
        self, observation: NDArray, envs: NDArray[np.intp], episode_start: NDArray[np.bool_] | None = None
    ) -> NDArray[np.float32]:
        """Advance the law of the envs ``envs`` only, one observation row each (one kernel call).

        Parameters
        ----------
        observation : ndarray
            ``(len(envs), n_actuators * N_FIELDS)`` observations in the layout's scaling.
        envs : ndarray of int
            Env index of each row (distinct; the law state of the other envs is left as it is).
        episode_start : ndarray of bool or None
            Per row: reset that env's law state before the step.

        Returns
        -------
        ndarray
            ``(len(envs), n_actuators)`` float32 actions ``u / u_max`` in ``[-1, 1]``, the numbers
            :meth:`predict` gives for the same observations and law states.
        """
        obs = np.asarray(observation)
        if obs.dtype != np.float32:
            obs = obs.astype(np.float64)
        envs = np.ascontiguousarray(np.asarray(envs, dtype=np.int64).reshape(-1))
        n = len(envs)
        if obs.shape != (n, self._width):
            raise ValueError(f"observation of shape {obs.shape} does not fit {n} env(s) x "
                             f"{self.n_actuators} actuator(s) x {layout.N_FIELDS} fields")
        if n and envs.min() < 0:
            raise ValueError(f"env indices must be >= 0, got {envs.min()}")
        starts = (np.zeros(n, dtype=np.bool_) if episode_start is None
                  else np.ascontiguousarray(np.asarray(episode_start, dtype=np.bool_).reshape(n)))
        if n:
            self._grow(int(envs.max()) + 1)
        out = np.empty((n, self.n_actuators), dtype=np.float32)
        sig = np.empty((n, self.n_actuators, len(self.signals)), dtype=np.float64)
        self._run(np.ascontiguousarray(obs), envs, starts, out, sig)
        return out

    def log(self) -> dict[str, NDArray[np.float64]]:
        """Return the internal signals of the first env, ``{name: (T, n_actuators) array}`` (SI)."""
        arr = (np.stack(self._rows) if self._rows
               else np.zeros((0, self.n_actuators, len(self.signals))))
        arr = arr * self._units_f
        return {k: arr[:, :, i] for i, k in enumerate(self.signals)}


# ---- configs ------------------------------------------------------------------------------------
def load_config(
    cls: type, config: str | Path | dict[str, Any] | None, default_file: str | None, env_id: str | None = None
) -> list[Any]:
    """Validate a controller config into one ``cls`` instance per actuator.

    The config is the default YAML ``default_file`` (in ``configs/controllers/``), updated by its
    ``env_overrides[env_id]`` mapping when there is one (a tuning for that env), then by
    ``config`` (a mapping, or a path to a YAML file). The optional key ``per_actuator`` holds a
    list of mappings overriding fields for actuator 0, 1, ...; it is resolved by
    :func:`build_controller`. Unknown keys, wrong types and out-of-range values raise
    :class:`~ehagym.physics.params.ParameterError` naming the key and the allowed range.
    """
    data: dict[str, Any] = {}
    where = cls.__name__
    if default_file is not None:
        data.update(load_yaml(CONFIG_DIR / default_file))
        where = default_file
    overrides = data.pop("env_overrides", None) or {}
    if not isinstance(overrides, dict):
        raise ParameterError(f"{where}: env_overrides must map env ids to mappings")
    if env_id is not None and env_id in overrides:
        data.update(overrides[env_id])
    if isinstance(config, str | Path):
        data.update(load_yaml(config))
        where = str(config)
    elif isinstance(config, dict):
        data.update(copy.deepcopy(config))
    elif config is not None:
        raise ParameterError(f"config must be a mapping, a YAML path or None, got {type(config).__name__}")
    per = data.pop("per_actuator", None) or []
    data.pop("controller", None)
    if not isinstance(per, list) or not all(isinstance(d, dict) for d in per):
        raise ParameterError(f"{where}: per_actuator must be a list of mappings")
    base = params_from_dict(cls, data, where=where)
    out = [base]
    for i, over in enumerate(per):
        merged = {**dataclasses.asdict(base), **over}
        out.append(params_from_dict(cls, merged, where=f"{where}: per_actuator[{i}]"))
    return out


# ---- registry -----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class RegistryEntry:
    """One named controller of :mod:`agents`: its law, config schema and default config file."""

    module: str
    controller: str
    config_class: str
    config_file: str
    doc: str


REGISTRY: dict[str, RegistryEntry] = {
    "pi": RegistryEntry("agents.pi", "PIController", "PIConfig", "pi.yaml",
                        "the paper's PI, k_p = 100, k_i = 15 (SI)"),
    "pi_tuned": RegistryEntry("agents.pi", "PIController", "PIConfig", "pi_tuned.yaml",
                              "PI with faster gains than the paper's"),
    "qlf_dob": RegistryEntry("agents.qlf_dob", "QLFDOBController", "QLFDOBConfig", "qlf_dob_tuned.yaml",
                             "QLF-DOB baseline, eq. (23), tuned"),
    "qlf_dob_plain": RegistryEntry("agents.qlf_dob", "QLFDOBController", "QLFDOBConfig", "qlf_dob_plain.yaml",
                                   "QLF-DOB without start-up and saturation handling (ablation)"),
    "qlf_dob_paper": RegistryEntry("agents.qlf_dob", "QLFDOBController", "QLFDOBConfig", "qlf_dob_paper.yaml",
                                   "eq. (23) with the printed gains"),
    "qlf_dob_matched": RegistryEntry("agents.qlf_dob", "QLFDOBController", "QLFDOBConfig",
                                     "qlf_dob_matched.yaml", "eq. (23) with BLF-DSC's linearized poles"),
    "blf_dsc": RegistryEntry("agents.blf_dsc", "BLFDSCController", "BLFDSCConfig", "blf_dsc_tuned.yaml",
                             "the proposed BLF-DSC controller, eqs. (8)-(17), tuned"),
    "blf_dsc_plain": RegistryEntry("agents.blf_dsc", "BLFDSCController", "BLFDSCConfig", "blf_dsc_plain.yaml",
                                   "BLF-DSC without start-up and saturation handling (ablation)"),
    "blf_dsc_paper": RegistryEntry("agents.blf_dsc", "BLFDSCController", "BLFDSCConfig", "blf_dsc_paper.yaml",
                                   "BLF-DSC with the printed values"),
    "blf_dsc_bench": RegistryEntry("agents.blf_dsc", "BLFDSCController", "BLFDSCConfig", "blf_dsc_bench.yaml",
                                   "BLF-DSC for the 8-bit encoder (widened k_c1)"),
}


def _lookup(name: str) -> tuple[type, type, str]:
    if name not in REGISTRY:
        raise ValueError(f"unknown controller {name!r}; valid names are {list(CONTROLLERS)}")
    entry = REGISTRY[name]
    module = importlib.import_module(entry.module)
    return getattr(module, entry.controller), getattr(module, entry.config_class), entry.config_file


#: names accepted by :func:`make_controller`
CONTROLLERS = tuple(REGISTRY)


def controller_names() -> tuple[str, ...]:
    """Return the valid controller names."""
    return CONTROLLERS


def build_controller(
    name: str,
    params: Sequence[EHAParams],
    dt: float,
    config: str | Path | dict[str, Any] | None = None,
    k_c1: float | Sequence[float] | None = None,
    x3bar_bounds: Sequence[float] | Sequence[Sequence[float]] | None = None,
    log_signals: bool = True,
    env_id: str | None = None,
) -> MultiActuatorController:
    """Build controller ``name`` for actuators with nominal ``params`` without an env.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLERS`.
    params : sequence of EHAParams
        Nominal parameters, one per actuator.
    dt : float
        Control period [s].
    config : mapping, path or None
        Overrides of the default config of ``name`` (see :func:`load_config`).
    k_c1 : float or sequence or None
        Position-error barrier [m], scalar or per actuator (None: the config's).
    x3bar_bounds : (lo, hi) or sequence of (lo, hi) or None
        Load-pressure bounds [Pa] (None: Remark 4 of each actuator).
    log_signals : bool
        Record internal signals.
    env_id : str or None
        Env id whose ``env_overrides`` section of the default config applies.
    """
    cls, cfg_cls, default_file = _lookup(name)
    cfgs = load_config(cfg_cls, config, default_file, env_id)
    n = len(params)
    kc = [None] * n if k_c1 is None else list(np.broadcast_to(np.asarray(k_c1, dtype=float), (n,)))
    if x3bar_bounds is None:
        xb: list[Any] = [None] * n
    else:
        arr = np.asarray(x3bar_bounds, dtype=float)
        xb = [tuple(r) for r in np.broadcast_to(arr, (n, 2))]
    acts = [
        cls(p, dt, cfgs[i + 1] if i + 1 < len(cfgs) else cfgs[0], k_c1=kc[i],
            x3bar_bounds=xb[i], log_signals=log_signals)
        for i, p in enumerate(params)
    ]
    return MultiActuatorController(acts, name=name)


def make_controller(
    name: str, env: Any, config: str | Path | dict[str, Any] | None = None, log_signals: bool = True
) -> MultiActuatorController:
    """Build controller ``name`` for ``env`` (one instance per actuator).

    Reads ``env.unwrapped.dt`` (control period), ``n_actuators``, ``nominal_actuator_params``,
    ``k_c1`` and ``x3bar_bounds``, and the env id (for the config's ``env_overrides``); nothing
    about the true (randomized) plant.
    """
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; valid names are {list(CONTROLLERS)}")
    u = env.unwrapped
    params = list(u.nominal_actuator_params)
    if len(params) != int(u.n_actuators):
        raise ValueError(f"env has n_actuators={u.n_actuators} but {len(params)} nominal parameter sets")
    return build_controller(
        name, params, float(u.dt), config,
        k_c1=getattr(u, "k_c1", None), x3bar_bounds=getattr(u, "x3bar_bounds", None),
        log_signals=log_signals, env_id=_env_id(env),
    )


def _env_id(env: Any) -> str | None:
    spec = getattr(env, "spec", None) or getattr(env.unwrapped, "spec", None)
    return getattr(spec, "id", None)


# ---- saved configs as controllers (the ``config:PATH`` scheme) ----------------------------------
def resolve_config_file(path: str | Path) -> Path:
    """The YAML file of a controller config given by ``path``.

    A relative ``path`` naming a file shipped with the package (relative to ``ehagym.configs``,
    e.g. ``controllers/tuned/ideal/blf_dsc.yaml``) is that file, from any folder and after a
    non-editable install; any other ``path`` is a file on disk.

    Raises
    ------
    FileNotFoundError
        If neither exists.
    """
    rel = PurePosixPath(str(path))
    if str(path) and not rel.is_absolute():
        shipped = CONFIG_ROOT.joinpath(*rel.parts)
        if shipped.is_file():
            return Path(str(shipped))
    p = Path(path)
    if p.is_file():
        return p
    raise FileNotFoundError(f"controller config {str(path)!r}: no such file, neither shipped with ehagym "
                            "(relative to ehagym.configs, e.g. controllers/tuned/ideal/blf_dsc.yaml) "
                            "nor on disk")


def _configured_name(path: str | Path) -> tuple[str, Path]:
    """``(controller name, file)`` of a saved config: its ``controller:`` key names the law."""
    file = resolve_config_file(path)
    data = load_yaml(file)
    name = data.get("controller")
    if name not in REGISTRY:
        raise ParameterError(f"{file}: key 'controller' must name a registered controller "
                             f"{list(CONTROLLERS)}, got {name!r}")
    return str(name), file


def load_configured(path: str, env: Any) -> MultiActuatorController:
    """The controller of spec ``config:PATH``: the law its ``controller:`` key names, with the file's values.

    The file overrides that controller's default config (with the default's ``env_overrides`` for
    ``env``), as ``make_controller(name, env, config=PATH)`` does; ``ehagym tune`` writes such files
    (``configs/controllers/tuned/<setting>/<controller>.yaml``).
    """
    name, file = _configured_name(path)
    ctrl = make_controller(name, env, config=file)
    ctrl.name = f"config:{path}"
    return ctrl


def configured_files(path: str) -> list[Path]:
    """The files a ``config:PATH`` controller is built from: the saved config and its law's default."""
    name, file = _configured_name(path)
    return [file, Path(str(CONFIG_DIR / REGISTRY[name].config_file))]


#: The ``config`` scheme of the entry-point group ``ehagym.controller_schemes``.
CONFIG_SCHEME = ControllerScheme(
    load_configured, configured_files,
    doc="a saved controller config (its 'controller:' key names the law), e.g. a tuning result")
