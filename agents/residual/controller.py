"""A trained residual policy as a harness controller: ``residual:PATH``.

``ehagym evaluate --controllers blf_dsc,residual:models/residual_blf_dsc_sac`` builds a
:class:`ResidualController` with :func:`load_residual_controller`; the harness drives all the
episodes of a batch with one controller (:meth:`ResidualController.predict_rows`, one row per
episode), a single env is its row 0 (:meth:`ResidualController.predict`). It runs at the env's
control rate like any :class:`agents.base.Controller`: every env step it advances the base
controller (one batched call for all rows); every ``n_hold`` steps it asks the SB3 policy
(deterministic) for a new residual on the normalized features, exactly as
:class:`agents.residual.wrapper.ResidualWrapper` and the training vector env do (the mechanics of
:class:`agents.residual.core.ResidualCore`), and returns ``clip(u_base + scale * a, -1, 1)``.
A policy output that is not finite is replaced by zero (the base command is applied for that
hold) and counted (:meth:`ResidualController.counts`, which the harness stores in each episode's
``controller_counts``). Which episodes share a batch changes none of an episode's numbers.

``PATH`` is a run folder (``model.zip``, ``vecnormalize.pkl``, ``config.yaml``; e.g. a committed
``models/...`` folder or a ``train.out``), its ``best/`` folder, or a model zip with its
``config.yaml`` in the same folder or the one above and its VecNormalize statistics beside it
(``vecnormalize.pkl``, or ``<prefix>_vecnormalize_<n>_steps.pkl`` for a checkpoint).
SB3 and torch are imported only here, when such a controller is built.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.residual.config import TrainConfig, describe_error, from_dict, require_rl
from agents.residual.core import ResidualCore, n_features
from agents.residual.wrapper import resolve_base_config
from ehagym.envs import layout
from ehagym.physics.params import load_yaml
from ehagym.registry import ControllerScheme

__all__ = ["PREFIX", "RESIDUAL_SCHEME", "ResidualController", "config_of", "load_residual_controller",
           "model_files", "resolve_paths"]

#: The controller-spec prefix registered with the evaluation harness.
PREFIX = "residual"


def resolve_paths(path: str | Path) -> tuple[Path, Path | None, Path]:
    """Return ``(model_zip, vecnormalize_pkl or None, config_yaml)`` for a ``residual:PATH``.

    Raises
    ------
    FileNotFoundError
        If the model or its config cannot be found.
    """
    p = Path(path)
    if p.is_dir():
        for name in ("model.zip", "best_model.zip"):
            if (p / name).is_file():
                p = p / name
                break
        else:
            raise FileNotFoundError(f"residual:{path}: no model.zip or best_model.zip in {str(path)!r}")
    if not p.is_file():
        raise FileNotFoundError(f"residual:{path}: {str(p)!r} does not exist")
    here = (p.parent, p.parent.parent)
    cfg = next((d / "config.yaml" for d in here if (d / "config.yaml").is_file()), None)
    if cfg is None:
        raise FileNotFoundError(f"residual:{path}: no config.yaml beside {p} or in its parent folder")
    m = re.fullmatch(r"(.*)_(\d+)_steps\.zip", p.name)
    vn = p.parent / (f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl" if m else "vecnormalize.pkl")
    return p, (vn if vn.is_file() else None), cfg


def _load_obs_rms(path: Path | None) -> tuple[NDArray | None, NDArray | None, float, float]:
    """``(mean, var, clip_obs, epsilon)`` of a saved ``VecNormalize`` (``None`` arrays: no normalization)."""
    if path is None:
        return None, None, np.inf, 0.0
    try:
        with open(path, "rb") as fh:
            vn = pickle.load(fh)  # noqa: S301 - our own training output
        if not getattr(vn, "norm_obs", True):
            return None, None, np.inf, 0.0
        return (np.asarray(vn.obs_rms.mean), np.asarray(vn.obs_rms.var), float(vn.clip_obs),
                float(vn.epsilon))
    except Exception as err:
        raise ValueError(f"{path}: not readable VecNormalize statistics ({describe_error(err)})") from err


class ResidualController:
    """A residual policy on its base controller behind the :class:`agents.base.Controller` protocol.

    One controller drives one env (:meth:`predict`) or the episodes of a harness batch side by
    side (:meth:`predict_rows`, row ``i`` an episode of its own); one env is the batch of one row
    ``0``, so both give an episode the same numbers. The residual mechanics of every row are those
    of :class:`agents.residual.core.ResidualCore` (the training envs'), the policy runs
    once per row and decision (:meth:`policy`).

    Parameters
    ----------
    model : object
        The SB3 model (anything with ``predict(obs, deterministic=True)``).
    config : TrainConfig
        The run's config (residual settings; the env must match its control period).
    env : gymnasium.Env
        The env the controller will drive (for ``dt``, ``n_actuators`` and the nominal parameters).
    obs_rms : tuple
        ``(mean, var, clip_obs, epsilon)`` of the training ``VecNormalize`` (``mean=None``: none).
    name : str
        Label.
    """

    def __init__(self, model: Any, config: TrainConfig, env: Any, obs_rms: tuple[Any, Any, float, float],
                 name: str = "residual") -> None:
        self.model = model
        self.config = config
        self.name = name
        self.core = ResidualCore(env, config.residual)
        self.n_actuators = self.core.n_actuators
        self.n_hold = self.core.n_hold
        self._mean, self._var, self._clip, self._eps = obs_rms
        self.reset()

    def reset(self) -> None:
        """Start of an episode in every row."""
        if self.core.base is not None:
            self.core.base.reset()
        self.core.reset(np.arange(self.core.N))
        self._k = np.zeros(self.core.N, np.int64)  # env steps of each row's episode so far
        # the log, one block per call: (rows, u_base, residual, u_applied, nonfinite)
        self._blocks: list[tuple[NDArray, ...]] = []
        self._since = np.zeros(self.core.N, np.int64)  # each row's episode starts at this block

    def _grow(self, n: int) -> None:
        extra = n - self.core.N
        if extra > 0:
            self.core.grow(n)
            self._k = np.concatenate([self._k, np.zeros(extra, np.int64)])
            self._since = np.concatenate([self._since, np.full(extra, len(self._blocks), np.int64)])

    def normalize(self, features: NDArray) -> NDArray:
        """The policy input: features normalized as by the training ``VecNormalize``."""
        if self._mean is None:
            return features
        return np.clip((features - self._mean) / np.sqrt(self._var + self._eps), -self._clip, self._clip)

    def policy(self, inputs: NDArray) -> NDArray[np.float32]:
        """The deterministic policy's residual actions ``(k, n_actuators)`` for normalized inputs ``(k, n)``.

        One forward pass per row, each the forward of an episode alone: torch's batched forward of
        the committed models differs from its one-row forward in the last bits (every batch size of
        2 to 64 rows, up to 3e-6 for ``models/residual_blf_dsc_td3_bench``; the matrix products take
        other kernels), and the residual must not depend on which episodes share a batch.
        """
        out = np.empty((len(inputs), self.n_actuators), np.float32)
        for r in range(len(inputs)):
            a, _ = self.model.predict(inputs[r:r + 1], deterministic=True)
            out[r] = np.asarray(a).reshape(self.n_actuators)
        return out

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Return ``(applied command, state)`` for one env observation (1-D, the env's layout): row 0.

        ``deterministic=False`` is not supported (the residual is the policy's deterministic action).
        """
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim != 1:
            raise ValueError(f"ResidualController.predict drives one env; got an observation of shape "
                             f"{obs.shape} (use predict_rows for a batch)")
        start = episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0])
        u = self.predict_rows(obs[None], np.zeros(1, np.int64), np.array([start]))
        return u[0], state

    def predict_rows(self, observation: NDArray, envs: NDArray[np.intp],
                     episode_start: NDArray[np.bool_] | None = None) -> NDArray[np.float32]:
        """Applied commands of the episodes in the rows ``envs``, one env observation each.

        Every env step advances the rows' base controllers; every ``n_hold`` steps of a row's
        episode the policy chooses its new residual.

        Parameters
        ----------
        observation : ndarray
            ``(len(envs), n_obs)`` env observations (the env's layout).
        envs : ndarray of int
            Row of each observation (distinct; the other rows are left as they are).
        episode_start : ndarray of bool or None
            Per row: the first observation of a new episode (its state starts afresh).

        Returns
        -------
        ndarray
            ``(len(envs), n_actuators)`` float32 commands ``clip(u_base + scale * a, -1, 1)``.
        """
        envs = np.asarray(envs, dtype=np.int64).reshape(-1)
        n = len(envs)
        width = self.n_actuators * layout.N_FIELDS
        obs = np.asarray(observation, dtype=np.float32)
        if obs.shape != (n, width):
            raise ValueError(f"observation of shape {obs.shape} does not fit {n} env(s) x "
                             f"{self.n_actuators} actuator(s) x {layout.N_FIELDS} fields")
        if n == 0:
            return np.zeros((0, self.n_actuators), np.float32)
        if envs.min() < 0:
            raise ValueError(f"env indices must be >= 0, got {envs.min()}")
        self._grow(int(envs.max()) + 1)
        core = self.core
        starts = (np.zeros(n, bool) if episode_start is None
                  else np.asarray(episode_start, dtype=bool).reshape(n))
        if starts.any():
            new = envs[starts]
            core.reset(new)
            self._k[new] = 0
            self._since[new] = len(self._blocks)
        core.observe(obs, envs, starts)
        bad = np.zeros(n, bool)
        now = self._k[envs] % self.n_hold == 0
        if now.any():
            rows = envs[now]
            a = self.policy(self.normalize(core.features(obs[now], rows)))
            bad[now] = ~core.decide(a, rows)  # non-finite: the base command for the hold
        self._k[envs] += 1
        res = core.residual(envs)
        u = core.applied(res, np.empty((n, self.n_actuators), np.float32), envs)
        self._blocks.append((envs.copy(), core.u_base[envs], res, u.copy(), bad))
        return u

    def counts(self, env: int | None = None) -> dict[str, int]:
        """Events of the episode so far in row ``env`` (``None``: row 0, the single env of :meth:`predict`).

        ``residual_nonfinite``: decisions whose policy output was not finite (the base command was
        applied for their hold).
        """
        i = 0 if env is None else int(env)
        return {"residual_nonfinite": int(self.core.n_nonfinite[i]) if i < self.core.N else 0}

    @property
    def n_features(self) -> int:
        """Length of the policy's input."""
        return n_features(self.n_actuators, self.config.residual.include_pressures)

    def log(self, env: int | None = None) -> dict[str, NDArray[np.float64]]:
        """Per-step base, residual and applied commands (normalized) of row ``env``'s episode.

        ``{name: (T, n_actuators)}``; ``env=None`` is row 0 (the single env of :meth:`predict`).
        """
        i = 0 if env is None else int(env)
        names = ("u_base", "residual", "u_applied", "residual_nonfinite")
        cols: list[list[NDArray]] = [[] for _ in names]
        first = int(self._since[i]) if i < self.core.N else len(self._blocks)
        for rows, *vals in self._blocks[first:]:
            hit = np.flatnonzero(rows == i)
            if len(hit):
                r = int(hit[0])
                for c, v in zip(cols, vals, strict=True):
                    c.append(v[r])
        na = self.n_actuators
        out = {k: np.asarray(c, dtype=float).reshape(-1, na) for k, c in zip(names[:3], cols, strict=False)}
        out["residual_nonfinite"] = np.repeat(np.asarray(cols[3], dtype=float)[:, None], na, axis=1)
        return out


def load_residual_controller(path: str | Path, env: Any) -> ResidualController:
    """Build the :class:`ResidualController` of ``residual:PATH`` for ``env`` (imports SB3 and torch).

    Raises
    ------
    ImportError
        If the ``rl`` extra (torch, SB3) is not installed.
    ValueError
        If the env's control period or actuator count does not match the model, or the model or
        its statistics cannot be read (the file is named).
    """
    require_rl(f"controller 'residual:{path}'")
    import torch as th

    from agents.residual.train import _algo_class

    th.set_num_threads(1)
    model_path, vn_path, cfg_path = resolve_paths(path)
    cfg = from_dict(load_yaml(cfg_path))
    obs_rms = _load_obs_rms(vn_path)
    try:
        model = _algo_class(cfg.algo).load(str(model_path), device="cpu")
    except Exception as err:
        raise ValueError(f"residual:{path}: {model_path} is not a readable {cfg.algo.upper()} model "
                         f"({describe_error(err)})") from err
    ctrl = ResidualController(model, cfg, env, obs_rms, name=f"{PREFIX}:{path}")
    want = model.observation_space.shape
    if want != (ctrl.n_features,):
        raise ValueError(f"residual:{path} expects {want[0]} features; this env gives "
                         f"{ctrl.n_features} (actuator count or include_pressures differ)")
    return ctrl


def config_of(path: str | Path) -> TrainConfig:
    """The training config of a ``residual:PATH`` (for seed checks), without loading the model."""
    return from_dict(load_yaml(resolve_paths(path)[2]))


def model_files(path: str | Path) -> list[Path]:
    """Every file a ``residual:PATH`` controller is loaded from: model, statistics, config, base config(s)."""
    from agents.base import REGISTRY

    model, vn, cfg = resolve_paths(path)
    res = from_dict(load_yaml(cfg)).residual
    base_cfg = [REGISTRY[res.base].config_path] if res.base in REGISTRY else []
    if isinstance(res.base_config, str):
        base_cfg.append(resolve_base_config(res.base_config, res.base)[0])
    return [model, *([vn] if vn is not None else []), cfg, *base_cfg]


#: The ``residual`` scheme of the entry-point group ``ehagym.controller_schemes``.
RESIDUAL_SCHEME = ControllerScheme(load_residual_controller, model_files,
                                   doc="a residual RL policy on its analytic base controller (ehagym train)")
