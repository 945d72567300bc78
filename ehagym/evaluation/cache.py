"""Per-episode result files and their content keys (what ``resume`` may reuse).

Each finished episode is written atomically to ``OUT/episodes/<controller>/seed_<s>.json`` with a
key hashing the controller's content (its config and every file it is built from:
:meth:`~ehagym.evaluation.controllers.ControllerEntry.fingerprint`), the env settings, the metric
window, the seed and the package version; a file is reused only when its key matches.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ehagym.evaluation.controllers import ControllerEntry
from ehagym.evaluation.episode import EpisodeResult

__all__ = ["CACHE_VERSION", "episode_key", "episode_path", "load_episode", "run_key"]

#: Version of the cache keys of episode files (a new key scheme never reuses old files).
CACHE_VERSION = 2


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


def load_episode(path: Path, key: str) -> EpisodeResult | None:
    """The episode stored at ``path`` if it was written with ``key``, else ``None`` (also if unreadable)."""
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if d.get("run_key") != key:
        return None
    try:
        return EpisodeResult.from_dict(d["result"])
    except (KeyError, TypeError, ValueError):
        return None
