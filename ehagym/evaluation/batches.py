"""How a run's episodes are cut into batches, and what a process keeps between its batches.

:func:`make_batches` groups tasks by scenario (:func:`batch_key`: the env id and every setting
except how an episode is drawn) into batches of nearly equal size, as many as the workers need and
as small as the memory cap of the recording buffers (:data:`MAX_BATCH_BYTES`) asks for.
:class:`_Cache` keeps, per process, the single envs (to draw records and build controllers), the
vector envs of each scenario and batch size, and the drawn episode records, so that a worker's
next batch (a tuning study's next trial) starts without building them again.
"""

from __future__ import annotations

import copy
import json
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any

from ehagym.envs.registration import make_env
from ehagym.envs.registration import register_envs as _import_envs
from ehagym.evaluation.outcome import EpisodeTask

__all__ = ["DRAW_KEYS", "MAX_BATCH_BYTES", "PLANES", "batch_key", "make_batches"]

#: The signals recorded per env, actuator and step, in the order of the recording buffer:
#: ``z1 .. end_stop`` are the step kernel's rows ``V_Z1 .. V_STOP`` (contiguous), then the true
#: position, error and load pressure, and the reference ``y_d`` [SI].
PLANES = ("z1", "x3bar_upper", "x3bar_lower", "u", "p_a", "p_b", "cavitation", "end_stop", "y", "e",
          "x3bar", "y_d")
#: Memory cap of one batch's recording buffers [bytes]: the batch size is at most
#: ``MAX_BATCH_BYTES / (8 len(PLANES) n_actuators n_steps)`` episodes.
MAX_BATCH_BYTES = 256 * 2**20

#: Env settings that only decide how an episode is drawn: episodes of settings that differ only in
#: these replay in one vector env (their records carry the drawn plant, load and reference).
DRAW_KEYS = ("randomize", "randomization")


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=repr)


def batch_key(task: EpisodeTask) -> str:
    """The scenario of a task: tasks with the same key can share one vector env.

    The env id and every env setting except :data:`DRAW_KEYS` (which plant is drawn travels in
    the episode record).
    """
    kw = {k: v for k, v in task.env_kwargs.items() if k not in DRAW_KEYS}
    return _canonical([task.env_id, kw])


def _n_steps_hint(task: EpisodeTask) -> int:
    """Control steps the task's episode runs at most, as far as its env says (buffers grow past it)."""
    env = _Cache.env(task.env_id, task.env_kwargs)
    limit = getattr(env.unwrapped, "max_steps", None)
    spec = getattr(env, "spec", None)
    if spec is not None and spec.max_episode_steps is not None:
        limit = spec.max_episode_steps if limit is None else min(int(limit), int(spec.max_episode_steps))
    if limit is None:
        limit = 1024
    return max(1, min(int(limit), int(task.max_steps)))


def make_batches(tasks: Sequence[EpisodeTask], n_workers: int = 1,
                 max_envs: int | None = None) -> list[list[EpisodeTask]]:
    """Group ``tasks`` into batches of one scenario each (:func:`batch_key`), as evenly as the workers need.

    Tasks of one scenario are ordered by seed (so the controllers of a seed share its drawn
    episode in one batch) and cut into ``max(n_workers, ceil(n / cap))`` batches of nearly equal
    size, ``cap`` the smaller of ``max_envs`` and the memory cap :data:`MAX_BATCH_BYTES` (1 for an
    env without ehagym's vector env: its episodes step one by one anyway, and each finished batch
    is saved). Which batch an episode runs in changes none of its numbers.

    Raises
    ------
    ValueError
        If ``n_workers`` or ``max_envs`` is below 1.
    """
    if n_workers < 1:
        raise ValueError(f"n_workers must be >= 1, got {n_workers}")
    if max_envs is not None and max_envs < 1:
        raise ValueError(f"max_envs must be >= 1, got {max_envs}")
    _import_envs()
    groups: dict[str, list[EpisodeTask]] = {}
    for t in tasks:
        groups.setdefault(batch_key(t), []).append(t)
    out: list[list[EpisodeTask]] = []
    n_groups = len(groups)
    for group in groups.values():
        group = sorted(group, key=lambda t: t.seed)
        env = _Cache.env(group[0].env_id, group[0].env_kwargs)
        n_act = int(getattr(env.unwrapped, "n_actuators", 1))
        steps = max(_n_steps_hint(t) for t in group)
        cap = max(1, MAX_BATCH_BYTES // (8 * len(PLANES) * n_act * steps))
        if not _is_vector_env(group[0]):
            cap = 1  # an env without ehagym's vector env steps one episode at a time anyway
        if max_envs is not None:
            cap = min(cap, max_envs)
        want = max(1, -(-n_workers // n_groups))  # batches this scenario should give the workers
        n_b = max(min(want, len(group)), -(-len(group) // cap))
        size = -(-len(group) // n_b)
        out += [group[i:i + size] for i in range(0, len(group), size)]
    return out


class _Cache:
    """What a process keeps between batches: single envs, vector envs and drawn episode records.

    A single env per env setting (to draw records and build controllers), a vector env per
    scenario and batch size (reset from records at every batch, so nothing of the last batch
    carries over), and the record of every (setting, seed) drawn (a tuning study replays its
    plants at every trial).
    """

    _envs: OrderedDict[str, Any] = OrderedDict()
    _venvs: OrderedDict[tuple[str, int], Any] = OrderedDict()
    _records: OrderedDict[tuple[str, int], dict[str, Any]] = OrderedDict()
    MAX_ENVS, MAX_VENVS, MAX_RECORDS = 32, 4, 20_000

    @classmethod
    def _put(cls, d: OrderedDict[Any, Any], key: Any, value: Any, cap: int) -> Any:
        d[key] = value
        while len(d) > cap:
            _, old = d.popitem(last=False)
            close = getattr(old, "close", None)
            if callable(close) and not isinstance(old, dict):
                close()
        return value

    @classmethod
    def env(cls, env_id: str, env_kwargs: Mapping[str, Any]) -> Any:
        key = _canonical([env_id, dict(env_kwargs)])
        if key in cls._envs:
            cls._envs.move_to_end(key)
            return cls._envs[key]
        return cls._put(cls._envs, key, make_env(env_id, env_kwargs), cls.MAX_ENVS)

    @classmethod
    def vector_env(cls, task: EpisodeTask, n: int) -> Any:
        import gymnasium as gym

        key = (batch_key(task), n)
        if key in cls._venvs:
            cls._venvs.move_to_end(key)
            return cls._venvs[key]
        env = cls.env(task.env_id, task.env_kwargs)
        spec = env.spec
        venv = gym.make_vec(spec.id, num_envs=n, vectorization_mode="vector_entry_point",
                            max_episode_steps=spec.max_episode_steps, **dict(task.env_kwargs))
        if not callable(getattr(venv, "step_arrays", None)):
            raise TypeError(f"{task.env_id}: the batched episode loop needs ehagym's vector env "
                            "(HydraulicVectorEnv.step_arrays)")
        return cls._put(cls._venvs, key, venv, cls.MAX_VENVS)

    @classmethod
    def record(cls, task: EpisodeTask) -> dict[str, Any]:
        """The episode record ``reset(seed=task.seed)`` draws in the task's own env settings."""
        key = (_canonical([task.env_id, task.env_kwargs]), int(task.seed))
        rec = cls._records.get(key)
        if rec is None:
            env = cls.env(task.env_id, task.env_kwargs)
            _, info = env.reset(seed=int(task.seed))
            rec = cls._put(cls._records, key, copy.deepcopy(info["episode"]), cls.MAX_RECORDS)
        return copy.deepcopy(rec)

    @classmethod
    def clear(cls) -> None:
        for d in (cls._envs, cls._venvs):
            for v in d.values():
                v.close()
            d.clear()
        cls._records.clear()


def _is_vector_env(task: EpisodeTask) -> bool:
    """Whether the task's env has ehagym's batched vector env (``step_arrays``)."""
    env = _Cache.env(task.env_id, task.env_kwargs)
    spec = getattr(env, "spec", None)
    entry = getattr(spec, "vector_entry_point", None) if spec is not None else None
    return isinstance(entry, str) and entry.startswith("ehagym.envs.vector:")

