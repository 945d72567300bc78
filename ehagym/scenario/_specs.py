"""Rebuilding frozen scenario dataclasses (references, loads) from their plain-dict specs."""

from __future__ import annotations

import dataclasses
from typing import Any

from pydantic import ValidationError

from ehagym.physics.params import SpecError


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
