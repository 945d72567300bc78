"""The controller registry of :mod:`agents`: the laws by name, their configs, ``config:PATH``.

Each law module (:mod:`agents.pi`, :mod:`agents.qlf_dob`, :mod:`agents.blf_dsc`, built on
:mod:`agents.law`) declares its names once with :func:`declare`, and ``pyproject.toml`` points the
entry points of ``ehagym.controllers`` at those declarations; :data:`REGISTRY` is read from the
entry points, so this module never imports the laws (they import it). :func:`build_controller` /
:func:`make_controller` build a name for a list of nominal actuator parameters or for an env. The
law base classes and the measurement indices are re-exported here from :mod:`agents.law`.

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
import functools
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from ehagym.configs import ROOT as CONFIG_ROOT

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
from ehagym import registry
from ehagym.physics.coupled import reflected_masses as arm_reflected_masses
from ehagym.physics.params import EHAParams, ParameterError, load_yaml, params_from_dict
from ehagym.registry import Controller, ControllerFactory, ControllerScheme, Reproduction

__all__ = [
    "CONFIG_CFG",
    "CONFIG_DIR",
    "CONFIG_SCHEME",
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
    "Law",
    "Meas",
    "MultiActuatorController",
    "Reproduction",
    "arm_reflected_masses",
    "build_controller",
    "config_path",
    "controller_names",
    "declare",
    "load_config",
    "load_configured",
    "make_controller",
    "resolve_config_file",
]

#: The shipped default controller configs (``configs/controllers/`` in the repository).
CONFIG_DIR = CONFIG_ROOT / "controllers"

# ---- configs ------------------------------------------------------------------------------------
def load_config(
    cls: type, config: str | Path | dict[str, Any] | None, default_file: str | Path | None,
    env_id: str | None = None
) -> list[Any]:
    """Validate a controller config into one ``cls`` instance per actuator.

    The config is the default YAML ``default_file`` (:func:`config_path`), updated by its
    ``env_overrides[env_id]`` mapping when there is one (a tuning for that env), then by
    ``config`` (a mapping, or a path to a YAML file). The optional key ``per_actuator`` holds a
    list of mappings overriding fields for actuator 0, 1, ...; it is resolved by
    :func:`build_controller`. Unknown keys, wrong types and out-of-range values raise
    :class:`~ehagym.physics.params.ParameterError` naming the key and the allowed range.
    """
    data: dict[str, Any] = {}
    where = cls.__name__
    if default_file is not None:
        data.update(load_yaml(config_path(default_file)))
        where = str(default_file)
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
class Law(ControllerFactory):
    """A named controller of the per-actuator framework: its law, config schema and default config.

    What each law module declares once per name (:func:`declare`) and ``pyproject.toml`` points
    to under the entry-point group ``ehagym.controllers``; :data:`REGISTRY`, the residual bases,
    the speed suite's laws and the reproduction's controllers are read from those declarations.
    """

    name: str = ""
    controller: type[ActuatorController] | None = None
    config_class: type | None = None
    config_file: str = ""

    @property
    def config_path(self) -> Path:
        """The default config file (a name in ``configs/controllers/``, or an absolute path)."""
        return config_path(self.config_file)


def config_path(file: str | Path) -> Path:
    """A default config file: a name in ``configs/controllers/`` (:data:`CONFIG_DIR`) or an absolute path."""
    p = Path(file)
    return p if p.is_absolute() else Path(str(CONFIG_DIR / str(file)))


def _box_path(box: str | Path | None) -> Path | None:
    if box is None:
        return None
    p = Path(box)
    return p if p.is_absolute() else Path(str(CONFIG_ROOT / "tuning" / str(box)))


def declare(name: str, controller: type[ActuatorController], config_class: type, config_file: str | Path,
            doc: str, *, box: str | Path | None = None, knobs: Any = None,
            reproduce: Reproduction | None = None) -> Law:
    """The declaration of the named controller ``name`` (the object its entry point names).

    Parameters
    ----------
    name : str
        The registered name (the entry point's name).
    controller : type
        The :class:`ActuatorController` subclass of the law.
    config_class : type
        Its config dataclass.
    config_file : str or path
        Its default config: a file name in ``configs/controllers/`` or an absolute path.
    doc : str
        One-line description.
    box : str or path or None
        Its search box for ``ehagym tune``: a file name in ``configs/tuning/`` or an absolute
        path (``None``: not tuned; a variant of a law declares none).
    knobs : callable or None
        ``knobs(point) -> config`` of the box (:class:`ehagym.registry.ControllerFactory`).
    reproduce : Reproduction or None
        Its place in the paper's reproduction.
    """
    return Law(functools.partial(make_controller, name), files=(config_path(config_file),), doc=doc,
               box=_box_path(box), knobs=knobs, reproduce=reproduce, name=name, controller=controller,
               config_class=config_class, config_file=str(config_file))


class _Registry(Mapping[str, Law]):
    """The registered :class:`Law` declarations by name (the entry points, read when asked)."""

    def _laws(self) -> dict[str, Law]:
        return {n: f for n, f in registry.factories().items() if isinstance(f, Law)}

    def __getitem__(self, name: str) -> Law:
        return self._laws()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._laws())

    def __len__(self) -> int:
        return len(self._laws())

    def __repr__(self) -> str:
        return f"REGISTRY({sorted(self._laws())})"


#: Every registered :class:`Law`, by name: the entry points of ``ehagym.controllers`` that are
#: laws of this framework (a third party's law declared with :func:`declare` included).
REGISTRY: Mapping[str, Law] = _Registry()


def __getattr__(name: str) -> Any:
    if name == "CONTROLLERS":  # names accepted by make_controller, read from the entry points
        return tuple(REGISTRY)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _lookup(name: str) -> tuple[type, type, str]:
    law = REGISTRY.get(name)
    if law is None:
        raise ValueError(f"unknown controller {name!r}; valid names are {list(REGISTRY)}")
    return law.controller, law.config_class, law.config_file


def controller_names() -> tuple[str, ...]:
    """Return the valid controller names."""
    return tuple(REGISTRY)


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
        A name of :data:`REGISTRY`.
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
    if name not in REGISTRY:
        raise ValueError(f"unknown controller {name!r}; valid names are {list(REGISTRY)}")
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
                             f"{list(REGISTRY)}, got {name!r}")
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
    return [file, REGISTRY[name].config_path]


#: The ``config`` scheme of the entry-point group ``ehagym.controller_schemes``.
CONFIG_SCHEME = ControllerScheme(
    load_configured, configured_files,
    doc="a saved controller config (its 'controller:' key names the law), e.g. a tuning result")
