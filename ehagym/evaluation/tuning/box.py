"""A controller's search box and the map from a point of it to a controller config.

The law's factory declares its box (:class:`ehagym.registry.ControllerFactory` ``box``; the
paper's laws ship theirs in ``configs/tuning/<law>.yaml``), or ``--box`` names one: a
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

from ehagym import registry
from ehagym.evaluation.runner import make_env
from ehagym.evaluation.tuning.plants import ENV_ID
from ehagym.physics.params import load_yaml

__all__ = ["Box", "config_from_params", "default_params", "edge_hits", "edge_verdict", "load_box"]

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


def load_box(controller: str, path: str | Path | None = None) -> Box:
    """Load and check the search box ``controller``'s factory declares (or ``path``).

    Raises
    ------
    ValueError
        No box for ``controller`` (the laws that declare one are listed), or a malformed entry.
    """
    declared = None
    if path is None and controller in registry.controller_names():
        declared = registry.factory(controller).box
    p = Path(path) if path is not None else Path(str(declared)) if declared is not None else None
    if p is None or not p.is_file():
        raise ValueError(f"no search box for controller {controller!r} ({p or 'none declared'}); "
                         f"the laws {registry.laws()} declare one, or pass --box")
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


def default_params(controller: str, box: Box) -> dict[str, Any]:
    """The point of ``box`` that is ``controller``'s default arm config (the warm start).

    A law whose factory's ``knobs`` has ``defaults(controller, box_params)`` maps its built
    default controller back to the point itself; otherwise the box's names are keys of the built
    controller's ``config``.

    Raises
    ------
    ValueError
        If the default is not a point of the box (a value outside it, or a default the law's knobs
        cannot express).
    """
    env = make_env(ENV_ID, {})
    try:  # the configs the controller is built with on the nominal arm (per actuator)
        ctrl = registry.make_controller(controller, env)
    finally:
        env.close()
    knobs = registry.factory(controller).knobs if controller in registry.controller_names() else None
    inverse = getattr(knobs, "defaults", None)
    out = inverse(ctrl, box.params) if inverse is not None else _plain_defaults(controller, ctrl, box)
    for name, spec in box.params.items():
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

    A law that declares ``knobs`` (:class:`ehagym.registry.ControllerFactory`) maps its points
    itself; otherwise the box's names are config keys.
    """
    if controller in registry.controller_names():
        knobs = registry.factory(controller).knobs
        if knobs is not None:
            return dict(knobs(dict(params)))
    return {name: float(v) if isinstance(v, int | float) else v for name, v in params.items()}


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
