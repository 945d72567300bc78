"""The package's Gymnasium ids: their registration, and building an env by id with clear errors.

``import ehagym`` calls :func:`register_envs` (each id with a string ``entry_point`` and a
batched ``vector_entry_point``, so registering imports no env module). :func:`make_env` is
``gymnasium.make`` with the env's keyword arguments checked first (:func:`env_kwarg_names`: the
fields of its scenario spec, :mod:`ehagym.spec`); an unknown id or keyword raises
:class:`~ehagym.physics.params.SpecError` listing the valid ones.

``import ehagym`` imports this module; the spec is imported when an env's arguments are asked for.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from ehagym.physics.params import SpecError

__all__ = ["ENV_IDS", "available_envs", "check_env_id", "env_kwarg_names", "make_env", "register_envs"]

#: Registered environment ids -> (entry point, vector entry point).
ENTRY_POINTS: dict[str, tuple[str, str]] = {
    "ehagym/EHA-v0": ("ehagym.envs.eha_env:EHAEnv", "ehagym.envs.vector:EHAVectorEnv"),
    "ehagym/HydraulicArm-v0": (
        "ehagym.envs.arm_env:HydraulicArmEnv", "ehagym.envs.vector:HydraulicArmVectorEnv"
    ),
}
#: Registered environment ids.
ENV_IDS = tuple(ENTRY_POINTS)


def register_envs() -> None:
    """Register the ids of :data:`ENV_IDS` with Gymnasium (those not registered yet)."""
    for env_id, (entry, vector_entry) in ENTRY_POINTS.items():
        if env_id in gym.registry:
            continue
        # 10 s at the default 1 ms control period; the envs also truncate at ``episode_length`` themselves.
        gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry, max_episode_steps=10_000)


def available_envs() -> list[str]:
    """Return the registered Gymnasium ids of this package (``ehagym/...``)."""
    return sorted(k for k in gym.registry if k.startswith("ehagym/"))


def check_env_id(env_id: str) -> None:
    """Raise :class:`SpecError` listing the valid ids if ``env_id`` is not registered (``mod:id`` imports)."""
    name = env_id
    if ":" in env_id:
        mod, name = env_id.split(":", 1)
        try:
            importlib.import_module(mod)
        except ImportError as err:
            raise SpecError(f"env id {env_id!r}: cannot import module {mod!r} ({err})") from None
    if name not in gym.registry:
        raise SpecError(f"unknown env id {env_id!r}; valid ids are {available_envs()}")


def env_kwarg_names(env_id: str) -> list[str] | None:
    """Keyword arguments of a registered env: its scenario spec's (:meth:`ScenarioSpec.kwarg_paths`).

    An env of another package has no scenario spec: its constructor's signature is then the only
    declaration of its arguments (``None`` if it takes ``**kwargs``).
    """
    from ehagym.spec import SPECS

    check_env_id(env_id)
    name = env_id.split(":", 1)[-1]
    cls = SPECS.get(name)
    if cls is not None:
        return sorted([*cls.kwarg_paths(), "spec", "render_mode", "max_episode_steps"])
    ep = gym.spec(name).entry_point
    if isinstance(ep, str):
        mod, attr = ep.split(":")
        ep = getattr(importlib.import_module(mod), attr)
    params = inspect.signature(ep).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return None
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return sorted([p.name for p in params if p.kind in kinds and p.name != "self"] + ["max_episode_steps"])


def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> Any:
    """``gymnasium.make(env_id, **env_kwargs)`` with clear errors for bad ids, keys and values.

    Raises
    ------
    SpecError
        On an unknown env id or keyword (the valid choices are listed) or a bad value.
    """
    kwargs = dict(env_kwargs or {})
    valid = env_kwarg_names(env_id)
    if valid is not None:
        bad = sorted(set(kwargs) - set(valid))
        if bad:
            raise SpecError(f"unknown env option(s) {bad} for {env_id}; valid options are {valid}")
    return gym.make(env_id, **kwargs)
