"""Rebuilding frozen scenario dataclasses (references, loads) from their plain-dict specs."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np
from pydantic import ValidationError

from ehagym.physics.params import SpecError


class Spec:
    """What the reference and load specs share: registration by ``kind``, ``sample``, ``to_dict``.

    A family's base class sets ``registry`` (``{kind: class}``); every subclass with a ``kind``
    enters it (:func:`spec_from_dict` builds from it).
    """

    kind: ClassVar[str] = ""
    registry: ClassVar[dict[str, type]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.kind:
            cls.registry[cls.kind] = cls

    def sample(self, rng: np.random.Generator) -> Any:
        """Return the concrete spec of one episode: ``self`` (random specs override this)."""
        return self

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form ``{"type": kind, field: value, ...}`` (lists for tuples, dicts for specs)."""
        out: dict[str, Any] = {"type": self.kind}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]  (the subclasses are dataclasses)
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = [x.to_dict() if isinstance(x, Spec) else x for x in v]
            out[f.name] = v
        return out


def _messages(err: ValidationError) -> str:
    """One line per error: the field (when one) with the value it got, and what is allowed."""
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        parts.append(f"{loc}: {msg} (got {e.get('input')!r})" if loc else msg)
    return "; ".join(parts)


def spec_from_dict(data: dict[str, Any], registry: dict[str, type], what: str) -> Any:
    """Build ``registry[data["type"]](**rest)`` with errors naming the bad type, key or value.

    Lists become tuples (JSON round trips turn tuples into lists).

    Raises
    ------
    SpecError
        If ``data`` is not a mapping, its ``"type"`` is not in ``registry``, a key is not a field,
        or a value is out of its range (the field and the allowed range are named).
    """
    if not isinstance(data, dict):
        raise SpecError(f"a {what} must be a dict with a 'type' key or a {what.capitalize()}, "
                        f"got {type(data).__name__}")
    d = dict(data)
    kind = d.pop("type", None)
    if kind not in registry:
        raise SpecError(f"{what} 'type' must be one of {sorted(registry)}, got {kind!r}")
    cls = registry[kind]
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise SpecError(f"{what} of type {kind!r}: unknown key(s) {unknown}; valid keys are {names}")
    for k, v in list(d.items()):
        if isinstance(v, list):
            d[k] = tuple(v)
    try:
        return cls(**d)
    except ValidationError as err:
        raise SpecError(f"{what} of type {kind!r}: {_messages(err)}") from None
