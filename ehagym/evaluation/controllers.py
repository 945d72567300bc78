"""The controllers of an evaluation: specs and objects resolved, keyed by content, built per episode.

A controller is given as a spec of the registry (:mod:`ehagym.registry`: ``NAME`` or
``SCHEME:PATH``) or as any object with ``predict`` (deep-copied for every episode). Its
:meth:`ControllerEntry.fingerprint` hashes its config and every file it is built from, so cached
episodes are reused only for the same controller content (:mod:`ehagym.evaluation.cache`).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import pickle
from collections.abc import Mapping, Sequence
from typing import Any, Literal

from pydantic import Field
from pydantic.dataclasses import dataclass

from ehagym import registry
from ehagym.physics.params import CONFIG

__all__ = ["ControllerEntry", "available_controllers", "build_controller", "resolve_controllers"]


def available_controllers() -> list[str]:
    """Return the registered controller names (entry-point group ``ehagym.controllers``)."""
    return registry.controller_names()


def _object_digest(obj: Any) -> str:
    """Content hash of a ``predict`` object: its pickle (the form it takes to a worker)."""
    try:
        blob = pickle.dumps(obj, protocol=5)
    except Exception:  # noqa: BLE001 - an unpicklable object runs only in this process
        blob = f"{type(obj).__module__}.{type(obj).__qualname__}:{id(obj)}".encode()
    return hashlib.sha256(blob).hexdigest()


@dataclass(config=CONFIG)
class ControllerEntry:
    """One controller to evaluate.

    Attributes
    ----------
    label : str
        Name in the results.
    kind : {"spec", "object"}
        A registry spec (``NAME`` or ``SCHEME:PATH``, :mod:`ehagym.registry`) or a ``predict``
        object.
    spec : str or object
        The spec string or the object.
    config : dict
        Config overrides (named controllers only).
    """

    label: str
    kind: Literal["spec", "object"]
    spec: Any
    config: dict[str, Any] = Field(default_factory=dict)

    def fingerprint(self) -> str:
        """Content hash of the controller: its config and every file it is built from."""
        if self.kind == "object":
            return _object_digest(self.spec)
        return registry.fingerprint(str(self.spec), self.config or None)

    def key(self) -> dict[str, Any]:
        """Return a JSON-able description identifying the controller by content (for resuming)."""
        obj = type(self.spec)
        spec = self.spec if self.kind == "spec" else f"{obj.__module__}.{obj.__qualname__}"
        return {"label": self.label, "kind": self.kind, "spec": spec, "config": self.config,
                "fingerprint": self.fingerprint()}


def resolve_controllers(
    controllers: Sequence[Any] | Mapping[str, Any],
    configs: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[ControllerEntry]:
    """Turn the user's controller list into :class:`ControllerEntry` items (validated).

    Parameters
    ----------
    controllers : sequence or mapping
        Registry specs (``NAME``, ``SCHEME:PATH``) or ``predict`` objects; a mapping gives
        ``{label: controller}``.
    configs : mapping, optional
        ``{label: config}`` for named controllers.

    Raises
    ------
    ValueError
        On an unknown controller name or scheme (the registered ones are listed), a duplicate
        label, or a config for a controller that is not evaluated or takes none.
    """
    if isinstance(controllers, Mapping):
        items = list(controllers.items())
    else:
        items = [(None, c) for c in controllers]
    if not items:
        raise ValueError("no controllers given")
    configs = dict(configs or {})
    out: list[ControllerEntry] = []
    for label, spec in items:
        if isinstance(spec, ControllerEntry):
            out.append(spec)
            continue
        if isinstance(spec, str):
            registry.parse_spec(spec)  # raises, listing the registered names and schemes
            entry = ControllerEntry(str(label or spec), "spec", spec)
        elif callable(getattr(spec, "predict", None)):
            lab = label or getattr(spec, "name", None) or type(spec).__name__
            entry = ControllerEntry(str(lab), "object", spec)
        else:
            raise ValueError(f"controller {spec!r} is neither a registry spec (NAME, SCHEME:PATH) nor an "
                             "object with predict()")
        out.append(dataclasses.replace(entry, config=dict(configs.get(entry.label, {}) or {})))
    labels = [e.label for e in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ValueError(f"duplicate controller label(s) {dup}; give a mapping {{label: controller}}")
    extra = sorted(set(configs) - set(labels))
    if extra:
        raise ValueError(
            f"config given for controller(s) {extra} that are not evaluated; evaluated: {labels}"
        )
    for e in out:
        if e.config and (e.kind != "spec" or registry.parse_spec(e.spec)[1] is not None):
            raise ValueError(f"controller {e.label!r} takes no config; got {sorted(e.config)}")
    return out


def build_controller(entry: ControllerEntry, env: Any) -> Any:
    """Instantiate the controller of ``entry`` for ``env``."""
    if entry.kind == "spec":
        return registry.make_controller(str(entry.spec), env, dict(entry.config) or None)
    return copy.deepcopy(entry.spec)
