"""A controller's search box and the map from a point of it to a controller config.

The box ships in ``configs/tuning/<controller>.yaml`` (or where the law's factory declares it): a
log-uniform range or a list of choices per knob, and the edges a winner may sit on for a declared
reason (``structural_edges``). :func:`config_from_params` turns a point into the config
:func:`ehagym.registry.make_controller` takes; :func:`default_params` is the point of the
controller's default config (the warm start); :func:`edge_hits` and :func:`edge_verdict` judge a
winner on an edge.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ehagym import registry
from ehagym.evaluation.runner import make_env
from ehagym.evaluation.tuning.plants import ENV_ID
from ehagym.physics.params import load_yaml

__all__ = ["Box", "box_dir", "config_from_params", "default_params", "edge_hits", "edge_verdict", "load_box"]

_BOX_DIR = "tuning"


@dataclasses.dataclass(frozen=True)
class Box:
    """A controller's search box: ``params`` (``{low, high, log}`` or ``{choices}``) and edges."""

    controller: str
    params: dict[str, dict[str, Any]]
    structural_edges: dict[str, str]

    def distributions(self) -> dict[str, Any]:
        """Optuna distributions of the box."""
        import optuna

        out: dict[str, Any] = {}
        for name, p in self.params.items():
            if "choices" in p:
                out[name] = optuna.distributions.CategoricalDistribution(list(p["choices"]))
            else:
                out[name] = optuna.distributions.FloatDistribution(
                    float(p["low"]), float(p["high"]), log=bool(p.get("log", False)))
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"params": self.params, "structural_edges": self.structural_edges}


def box_dir() -> Path:
    """Folder of the shipped search boxes (``configs/tuning``, package ``ehagym.configs``)."""
    from ehagym.configs import ROOT

    return Path(str(ROOT / _BOX_DIR))


def load_box(controller: str, path: str | Path | None = None) -> Box:
    """Load and check ``configs/tuning/<controller>.yaml`` (or ``path``).

    Raises
    ------
    ValueError
        No box for ``controller`` (the available ones are listed), or a malformed entry.
    """
    declared = None
    if path is None and controller in registry.controller_names():
        declared = registry.factory(controller).box
    p = Path(path) if path is not None else Path(str(declared)) if declared is not None else (
        box_dir() / f"{controller}.yaml")
    if not p.is_file():
        avail = sorted(f.stem for f in box_dir().glob("*.yaml"))
        raise ValueError(f"no search box for controller {controller!r} ({p}); boxes exist for {avail}")
    data = load_yaml(p)
    params = dict(data.get("params") or {})
    for name, spec in params.items():
        if "choices" in spec:
            if not spec["choices"]:
                raise ValueError(f"{p}: params.{name}.choices is empty")
            continue
        lo, hi = float(spec["low"]), float(spec["high"])
        if not (0.0 < lo < hi and math.isfinite(hi)):
            raise ValueError(f"{p}: params.{name} needs 0 < low < high, got ({lo}, {hi})")
        if not spec.get("log", False):
            raise ValueError(f"{p}: params.{name} must be log-uniform (log: true)")
    edges = {str(k): str(v) for k, v in (data.get("structural_edges") or {}).items()}
    for key in edges:
        name, _, side = key.rpartition(".")
        if name not in params or side not in ("low", "high"):
            raise ValueError(f"{p}: structural edge {key!r} must be <param>.low or <param>.high "
                             f"of a box parameter {sorted(params)}")
    return Box(str(data.get("controller", controller)), params, edges)


def _reflected() -> tuple[float, float]:
    from ehagym.physics.coupled import load_arm_plant_params, reflected_masses

    return reflected_masses(load_arm_plant_params())


def _default_k_theta(controller: str) -> list[list[float]]:
    """Per-actuator ``k_theta`` of ``controller``'s default arm config (read off the built controller)."""
    env = make_env(ENV_ID, {})
    try:
        ctrl = registry.make_controller(controller, env)
        return [[float(v) for v in a.config.k_theta] for a in ctrl.actuators[:2]]
    finally:
        env.close()


def default_params(controller: str, box: Box) -> dict[str, Any]:
    """The point of ``box`` that is ``controller``'s default arm config (the warm start).

    ``m_model`` is ``paper`` when the default leaves it unset, ``reflected`` when it holds the
    reflected masses (to 1e-5); ``tau`` its common value; ``k_theta_scale`` 1.

    Raises
    ------
    ValueError
        If the default is not a point of the box (a value outside it, or unequal ``tau``).
    """
    env = make_env(ENV_ID, {})
    try:  # the configs the controller is built with on the nominal arm (per actuator)
        ctrl = registry.make_controller(controller, env)
    finally:
        env.close()
    if not hasattr(ctrl, "actuators"):  # a law of another package: its config holds the box's names
        return _plain_defaults(controller, ctrl, box)
    per = [a.config for a in ctrl.actuators[:2]]
    base = per[0]
    out: dict[str, Any] = {}
    for name, spec in box.params.items():
        if name == "m_model":
            ms = [c.m_model for c in per]
            if all(m is None for m in ms):
                out[name] = "paper"
            elif all(m is not None for m in ms) and np.allclose(ms, _reflected(), rtol=1e-5):
                out[name] = "reflected"
            else:
                raise ValueError(f"{controller}: default m_model {ms} is neither 'paper' nor 'reflected'")
        elif name == "tau":
            if len(set(base.tau)) != 1:
                raise ValueError(f"{controller}: default tau {base.tau} is not one value")
            out[name] = float(base.tau[0])
        elif name == "k_theta_scale":
            out[name] = 1.0
        else:
            out[name] = float(getattr(base, name))
        v = out[name]
        if "choices" not in spec and not spec["low"] <= v <= spec["high"]:
            raise ValueError(f"{controller}: default {name} = {v} is outside the box "
                             f"[{spec['low']}, {spec['high']}]")
    return out


def _plain_defaults(controller: str, ctrl: Any, box: Box) -> dict[str, Any]:
    """The warm start of a law whose box names are its config keys: the built controller's ``config``."""
    cfg = getattr(ctrl, "config", None)
    out: dict[str, Any] = {}
    for name in box.params:
        v = cfg.get(name) if isinstance(cfg, Mapping) else getattr(cfg, name, None)
        if v is None:
            raise ValueError(f"{controller}: the warm start needs the default of {name!r} (a 'config' "
                             "attribute of the built controller); or pass --set tune.warm_start=false")
        out[name] = v if isinstance(v, str) else float(v)
    return out


def config_from_params(controller: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """Controller config (for :func:`ehagym.registry.make_controller`) of one point of the box.

    ``m_model``: ``"paper"`` (the paper's ``m_1f, m_2f``: the env's nominal masses) or
    ``"reflected"`` (:func:`ehagym.physics.coupled.reflected_masses` of the nominal arm), per actuator;
    ``tau`` sets the three filter constants; ``k_theta_scale`` multiplies the default per-actuator
    ``k_theta``. Other names are config keys. A law that declares ``knobs``
    (:class:`ehagym.registry.ControllerFactory`) maps its points itself.
    """
    if controller in registry.controller_names():
        knobs = registry.factory(controller).knobs
        if knobs is not None:
            return dict(knobs(dict(params)))
    cfg: dict[str, Any] = {}
    per: list[dict[str, Any]] = [{}, {}]
    for name, v in params.items():
        if name == "m_model":
            if v not in ("paper", "reflected"):
                raise ValueError(f"m_model must be 'paper' or 'reflected', got {v!r}")
            masses = (None, None) if v == "paper" else _reflected()
            cfg["m_model"] = None
            for i in range(2):
                per[i]["m_model"] = None if masses[i] is None else float(masses[i])
        elif name == "tau":
            cfg["tau"] = [float(v)] * 3
        elif name == "k_theta_scale":
            for i, kt in enumerate(_default_k_theta(controller)):
                per[i]["k_theta"] = [float(v) * k for k in kt]
        else:
            cfg[name] = float(v) if isinstance(v, int | float) else v
    if any(per):
        cfg["per_actuator"] = per
    return cfg


def edge_hits(params: Mapping[str, Any], box: Box, tol: float = 0.02) -> list[dict[str, Any]]:
    """Box parameters whose value lies within ``tol`` of the log box width of an edge.

    Returns
    -------
    list of dict
        ``{"param", "edge" ("low"/"high"), "value", "structural" (the declared reason or None),
        "inward" (the value moved 2x inward, kept inside the box)}``.
    """
    out = []
    for name, spec in box.params.items():
        if "choices" in spec or name not in params:
            continue
        lo, hi, v = math.log(spec["low"]), math.log(spec["high"]), math.log(float(params[name]))
        width = hi - lo
        for edge, e, inward in (("low", lo, 2.0), ("high", hi, 0.5)):
            if abs(v - e) <= tol * width:
                new = min(max(float(params[name]) * inward, spec["low"]), spec["high"])
                out.append({"param": name, "edge": edge, "value": float(params[name]),
                            "structural": box.structural_edges.get(f"{name}.{edge}"), "inward": new})
    return out


def edge_verdict(structural: str | None, relative_change: float | None, flat_tol: float) -> str:
    """``"structural"`` (declared edge), ``"flat"`` (2x inward within ``flat_tol``) or ``"unexplained"``."""
    if structural:
        return "structural"
    if relative_change is None or not math.isfinite(relative_change):
        return "unexplained"
    return "flat" if abs(relative_change) <= flat_tol else "unexplained"
