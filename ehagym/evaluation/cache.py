"""Per-episode result files and their content keys (what ``resume`` may reuse).

Each finished episode is written atomically (:func:`write_episode`) to
``OUT/episodes/<controller>/seed_<s>.json`` with a key hashing the controller's content (its config
and every file it is built from: :meth:`~ehagym.evaluation.controllers.ControllerEntry.fingerprint`),
the env settings, the metric window, the seed and the package version, and with a SHA-256 checksum
of the key and the result. :func:`load_episode` reuses a file only when its key matches, its
checksum matches its content, and the controller label and seed it stores are those of its path;
any other file (edited values, a file copied to another seed, a file without a checksum, not an
episode at all) is recomputed.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from ehagym.evaluation.controllers import ControllerEntry
from ehagym.evaluation.outcome import EpisodeResult
from ehagym.evaluation.results import atomic_write_text
from ehagym.evaluation.stats import strict_json

__all__ = ["CACHE_VERSION", "checksum", "episode_key", "episode_path", "load_episode", "run_key",
           "write_episode", "write_episodes"]

#: Version of the cache keys of episode files (a new key scheme never reuses old files).
CACHE_VERSION = 2
#: Threads of :func:`write_episodes`.
WRITE_THREADS = 16


def run_key(env_id: str, env_kwargs: Mapping[str, Any], entry: ControllerEntry, transient: float,
            t_end: float | None) -> str:
    """Content key of a (controller, env settings, window) run.

    It hashes the controller's fingerprint (its config and every file it is built from), the env
    settings, the metric window and the package version.
    """
    from ehagym import __version__

    blob = json.dumps(
        {"v": CACHE_VERSION, "ehagym": __version__, "env_id": env_id, "env_kwargs": env_kwargs,
         "controller": entry.key(), "transient": transient, "t_end": t_end},
        sort_keys=True, default=repr,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def episode_key(run_key: str, seed: int) -> str:
    """Cache key of one episode file: the run's key and the seed."""
    return hashlib.sha256(f"{run_key}:{seed}".encode()).hexdigest()[:16]


def episode_path(out: Path, label: str, seed: int) -> Path:
    """File of the episode of controller ``label`` on ``seed`` under the output folder ``out``."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
    return out / "episodes" / safe / f"seed_{seed}.json"


def checksum(key: str, result: Mapping[str, Any]) -> str:
    """SHA-256 of an episode file's key and result (canonical JSON: sorted keys, no spaces)."""
    blob = json.dumps({"run_key": key, "result": result}, sort_keys=True, separators=(",", ":"),
                      allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()


def write_episode(out: Path, run_key: str, result: EpisodeResult) -> Path:
    """Write ``result`` atomically to its :func:`episode_path`, with its key and checksum; return the path."""
    key = episode_key(run_key, result.seed)
    data = strict_json(result.to_dict())
    path = episode_path(out, result.controller, result.seed)
    atomic_write_text(path, json.dumps({"run_key": key, "result": data, "sha256": checksum(key, data)},
                                       allow_nan=False))
    return path


def write_episodes(out: Path, items: Sequence[tuple[str, EpisodeResult]]) -> list[Path]:
    """:func:`write_episode` of every ``(run_key, result)``, on :data:`WRITE_THREADS` threads; the paths.

    Each file is written and synced to disk as by :func:`write_episode`; a write mostly waits for
    its ``fsync``, and concurrent ones share the file system's journal commits (a batch of 150
    episodes: about 0.15 s instead of 1 s one by one).
    """
    if len(items) <= 1:
        return [write_episode(out, key, r) for key, r in items]
    with ThreadPoolExecutor(min(WRITE_THREADS, len(items))) as pool:
        return list(pool.map(lambda item: write_episode(out, *item), items))


def load_episode(path: Path, key: str, label: str | None = None, seed: int | None = None
                 ) -> EpisodeResult | None:
    """The episode stored at ``path`` if it is the one asked for, else ``None``.

    It is the one asked for when the file was written with ``key``, its checksum matches its
    content, and the controller label and seed it stores give back ``path`` (and are ``label`` and
    ``seed`` when given). An unreadable file, or one that is not an episode file, is ``None`` too.
    """
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or d.get("run_key") != key or not isinstance(d.get("result"), dict):
        return None
    try:
        if d.get("sha256") != checksum(key, d["result"]):
            return None
        r = EpisodeResult.from_dict(d["result"])
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
    if (label is not None and r.controller != label) or (seed is not None and r.seed != seed):
        return None
    if episode_path(path.parents[2], r.controller, r.seed) != path:
        return None
    return r
