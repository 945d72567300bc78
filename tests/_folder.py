"""What a results folder holds, to check that a refused or failed run left it as it was."""

from __future__ import annotations

import hashlib
from pathlib import Path

#: files a run may add to a folder without touching its results (the folder lock and its holder)
LOCK_FILES = (".ehagym.lock", ".ehagym.lock.holder")


def digest(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under ``folder`` (its lock files left out)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name not in LOCK_FILES}
