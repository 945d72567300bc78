"""Rebuilding frozen scenario dataclasses (references, loads) from their plain-dict specs."""

from __future__ import annotations

import dataclasses
from typing import Any


def spec_from_dict(data: dict[str, Any], registry: dict[str, type], what: str) -> Any:
    """Build ``registry[data["type"]](**rest)`` with errors naming the bad type or key.

    Lists become tuples (JSON round trips turn tuples into lists).

    Raises
    ------
    ValueError
        If ``data`` is not a mapping, its ``"type"`` is not in ``registry`` or a key is not a field.
    """
    if not isinstance(data, dict):
        raise ValueError(f"a {what} must be a dict with a 'type' key or a {what.capitalize()}, "
                         f"got {type(data).__name__}")
    d = dict(data)
    kind = d.pop("type", None)
    if kind not in registry:
        raise ValueError(f"{what} 'type' must be one of {sorted(registry)}, got {kind!r}")
    cls = registry[kind]
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise ValueError(f"{what} of type {kind!r}: unknown key(s) {unknown}; valid keys are {names}")
    for k, v in list(d.items()):
        if isinstance(v, list):
            d[k] = tuple(v)
    try:
        return cls(**d)
    except TypeError as err:
        raise ValueError(f"{what} of type {kind!r}: {err}") from None
