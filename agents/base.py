"""The controller registry of :mod:`agents`: the laws by name, their configs, ``config:PATH``.

Each name of :data:`REGISTRY` is a law of :mod:`agents.pi`, :mod:`agents.qlf_dob` or
:mod:`agents.blf_dsc` (built on :mod:`agents.law`) with a default config file of
``configs/controllers/``; :func:`build_controller` / :func:`make_controller` build it for a list
of nominal actuator parameters or for an env. The law base classes and the measurement indices
are re-exported here from :mod:`agents.law`.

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
from collections.abc import Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from ehagym.configs import ROOT as CONFIG_ROOT

from agents.blf_dsc import BLFDSCConfig, BLFDSCController
from agents.law import (
    CONFIG_CFG,
    P_A,
    P_B,
    U_PREV,
    X_V,
    Y_D,
    YD1,
    YD2,
    YD3,
    YD4,
    YDOT,
    ActuatorController,
    E,
    Meas,
    MultiActuatorController,
    Y,
)
from agents.pi import PIConfig, PIController
from agents.qlf_dob import QLFDOBConfig, QLFDOBController
from ehagym.physics.coupled import reflected_masses as arm_reflected_masses
from ehagym.physics.params import EHAParams, ParameterError, load_yaml, params_from_dict
from ehagym.registry import Controller, ControllerScheme

__all__ = [
    "CONFIG_CFG",
    "CONFIG_DIR",
    "CONFIG_SCHEME",
    "CONTROLLERS",
    "E",
    "P_A",
    "P_B",
    "REGISTRY",
    "U_PREV",
    "X_V",
    "Y",
    "YD1",
    "YD2",
    "YD3",
    "YD4",
    "YDOT",
    "Y_D",
    "ActuatorController",
    "Controller",
    "Meas",
    "MultiActuatorController",
    "RegistryEntry",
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

    controller: type[ActuatorController]
    config_class: type
    config_file: str
    doc: str


_PI = (PIController, PIConfig)
_QLF = (QLFDOBController, QLFDOBConfig)
_BLF = (BLFDSCController, BLFDSCConfig)

REGISTRY: dict[str, RegistryEntry] = {
    "pi": RegistryEntry(*_PI, "pi.yaml", "the paper's PI, k_p = 100, k_i = 15 (SI)"),
    "pi_tuned": RegistryEntry(*_PI, "pi_tuned.yaml", "PI with faster gains than the paper's"),
    "qlf_dob": RegistryEntry(*_QLF, "qlf_dob_tuned.yaml", "QLF-DOB baseline, eq. (23), tuned"),
    "qlf_dob_plain": RegistryEntry(*_QLF, "qlf_dob_plain.yaml",
                                   "QLF-DOB without start-up and saturation handling (ablation)"),
    "qlf_dob_paper": RegistryEntry(*_QLF, "qlf_dob_paper.yaml", "eq. (23) with the printed gains"),
    "qlf_dob_matched": RegistryEntry(*_QLF, "qlf_dob_matched.yaml",
                                     "eq. (23) with BLF-DSC's linearized poles"),
    "blf_dsc": RegistryEntry(*_BLF, "blf_dsc_tuned.yaml",
                             "the proposed BLF-DSC controller, eqs. (8)-(17), tuned"),
    "blf_dsc_plain": RegistryEntry(*_BLF, "blf_dsc_plain.yaml",
                                   "BLF-DSC without start-up and saturation handling (ablation)"),
    "blf_dsc_paper": RegistryEntry(*_BLF, "blf_dsc_paper.yaml", "BLF-DSC with the printed values"),
    "blf_dsc_bench": RegistryEntry(*_BLF, "blf_dsc_bench.yaml",
                                   "BLF-DSC for the 8-bit encoder (widened k_c1)"),
}


def _lookup(name: str) -> tuple[type, type, str]:
    if name not in REGISTRY:
        raise ValueError(f"unknown controller {name!r}; valid names are {list(CONTROLLERS)}")
    entry = REGISTRY[name]
    return entry.controller, entry.config_class, entry.config_file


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
