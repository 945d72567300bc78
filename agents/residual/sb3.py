"""A saved stable-baselines3 model as a harness controller: ``sb3:ALGO:PATH`` or ``sb3:PATH``.

The model acts on the env's own observation (no base controller, no normalization): the spec for
a policy trained directly on an ehagym env. ``ALGO`` (``SAC``, ``PPO``, ...) names the algorithm;
without it the algorithm is read from the zip's saved ``data`` (the policy class's module, PPO's
``clip_range``). SB3 is imported only when such a controller is built.

The controller (:class:`SB3Controller`) drives one env (``predict``, the model's own) or the
episodes of a harness batch (``predict_rows``), with one forward pass per row: see
:meth:`SB3Controller.predict_rows`.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.residual.config import describe_error, require_rl
from ehagym.registry import ControllerScheme

__all__ = ["SB3_ALGOS", "SB3_SCHEME", "SB3Controller", "guess_algo", "load_sb3_controller", "load_sb3_model",
           "split_spec"]

SB3_ALGOS = ("A2C", "DDPG", "PPO", "SAC", "TD3")


def split_spec(path: str) -> tuple[str | None, Path]:
    """Split the ``[ALGO:]PATH`` part of an ``sb3:`` spec into ``(algo or None, path)``."""
    head, sep, rest = path.partition(":")
    if sep and head.upper() in SB3_ALGOS:
        return head.upper(), Path(rest)
    return None, Path(path)


def guess_algo(data: Mapping[str, Any]) -> str | None:
    """Guess the SB3 algorithm of a saved model from its ``data`` (policy module, hyperparameters)."""
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for name in ("SAC", "TD3"):  # DDPG models use TD3's policy and load as TD3
        if f".{name.lower()}." in f".{module}.":
            return name
    if "clip_range" in data:
        return "PPO"
    if "normalize_advantage" in data or "use_rms_prop" in data:
        return "A2C"
    return None


def _files(path: str) -> list[Path]:
    algo, p = split_spec(path)
    if not p.is_file():
        head, sep, rest = path.partition(":")
        if algo is None and sep and Path(rest).is_file():
            raise ValueError(f"sb3:{path}: unknown SB3 algorithm {head!r}; valid algorithms are "
                             f"{list(SB3_ALGOS)} (or none: sb3:PATH reads it from the zip)")
        raise FileNotFoundError(f"SB3 model file {os.fspath(p)!r} does not exist")
    return [p]


def load_sb3_model(path: str, env: Any = None) -> Any:
    """Load the SB3 model of ``[ALGO:]PATH`` (on the CPU; SB3 imported only here).

    Raises
    ------
    FileNotFoundError
        If the model file does not exist.
    ImportError
        If stable-baselines3 is not installed.
    ValueError
        If the algorithm is not named and cannot be read from the zip, or the zip is not a readable
        SB3 model (the file is named).
    """
    algo, p = split_spec(path)
    _files(path)
    require_rl(f"controller 'sb3:{path}'")
    import stable_baselines3 as sb3

    try:
        if algo is None:
            with zipfile.ZipFile(p) as zf:
                algo = guess_algo(json.loads(zf.read("data").decode()))
            if algo is None:
                raise ValueError(f"{p}: cannot tell the SB3 algorithm from the saved data; use "
                                 f"'sb3:ALGO:{p}' with ALGO one of {list(SB3_ALGOS)}")
        return getattr(sb3, algo).load(str(p), device="cpu")
    except ValueError:
        raise
    except Exception as err:
        raise ValueError(f"sb3:{path}: {p} is not a readable SB3 model ({describe_error(err)})") from err


class SB3Controller:
    """A saved SB3 model on the env's observation behind the :class:`agents.base.Controller` protocol.

    Parameters
    ----------
    model : object
        The SB3 model (``predict(obs, state, episode_start, deterministic)``).
    name : str
        Label.
    """

    def __init__(self, model: Any, name: str = "sb3") -> None:
        self.model = model
        self.name = name

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray, Any]:
        """The model's ``predict`` (one env or a batch, as SB3 takes it)."""
        return self.model.predict(observation, state=state, episode_start=episode_start,
                                  deterministic=deterministic)

    def predict_rows(self, observation: NDArray, envs: NDArray[np.intp],
                     episode_start: NDArray[np.bool_] | None = None) -> NDArray[np.float32]:
        """Deterministic actions ``(k, n_actuators)`` of the episodes in the rows ``envs`` (one row each).

        Each row is its own forward pass, the model's ``predict`` of that episode alone (a 1-D
        observation): torch's forward of a batch differs from the one-row forward in the last bits
        (the matrix products take other kernels; measured on every committed model for 2 to 64
        rows), and an episode's actions must not depend on which episodes share its batch. The
        policy keeps no state between steps, so ``envs`` and ``episode_start`` change nothing.
        """
        obs = np.asarray(observation)
        if obs.ndim != 2 or obs.shape[0] != len(envs):
            raise ValueError(f"observation of shape {obs.shape} does not fit {len(envs)} env(s)")
        rows = [np.asarray(self.model.predict(obs[r], deterministic=True)[0]) for r in range(len(obs))]
        return np.stack(rows) if rows else np.zeros((0,) + tuple(self.model.action_space.shape), np.float32)


def load_sb3_controller(path: str, env: Any = None) -> SB3Controller:
    """The :class:`SB3Controller` of ``sb3:[ALGO:]PATH`` (:func:`load_sb3_model`)."""
    return SB3Controller(load_sb3_model(path, env), name=f"sb3:{path}")


#: The ``sb3`` scheme of the entry-point group ``ehagym.controller_schemes``.
SB3_SCHEME = ControllerScheme(load_sb3_controller, _files,
                              doc="a stable-baselines3 model zip on the env's observation")
