"""The ``ehagym`` subcommands ``agents`` provides (entry-point group ``ehagym.commands``).

``pyproject.toml`` declares each object below under the group (:mod:`ehagym.registry`). The
module behind a command is imported only when it runs, so ``ehagym --help`` imports neither torch
nor SB3.
"""

from __future__ import annotations

from types import ModuleType

from ehagym.registry import Command

__all__ = ["train"]


def _train() -> ModuleType:
    from agents.residual import train as module

    return module


#: ``ehagym train``: :mod:`agents.residual.train` (SB3 and torch, the optional extra ``rl``).
train = Command.deferred(_train, "train a residual RL policy (needs ehagym[rl])")
