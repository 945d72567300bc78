"""A trained residual policy as a harness controller: ``residual:PATH``.

``ehagym evaluate --controllers blf_dsc,residual:models/residual_blf_dsc_sac`` builds a
:class:`ResidualController` per episode with :func:`load_residual_controller`. It runs at the env's
control rate like any :class:`agents.base.Controller`: every env step it advances the base
controller; every ``n_hold`` steps it asks the SB3 policy (deterministic) for a new residual on the
normalized features, exactly as :class:`agents.residual.wrapper.ResidualWrapper` does in training
(both use :class:`agents.residual.wrapper.ResidualCore`), and returns
``clip(u_base + scale * a, -1, 1)``. A policy output that is not finite is replaced by zero (the
base command is applied for that hold) and counted (:meth:`ResidualController.counts`, which the
harness stores in each episode's ``controller_counts``).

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
from agents.residual.wrapper import ResidualCore, n_features, resolve_base_config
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
        self._mean, self._var, self._clip, self._eps = obs_rms
        self._log: dict[str, list[NDArray]] = {}
        self.reset()

    def reset(self) -> None:
        """Start of an episode."""
        self.core.reset()
        self._k = 0
        self._log = {"u_base": [], "residual": [], "u_applied": [], "residual_nonfinite": []}

    def normalize(self, features: NDArray) -> NDArray:
        """The policy input: features normalized as by the training ``VecNormalize``."""
        if self._mean is None:
            return features
        return np.clip((features - self._mean) / np.sqrt(self._var + self._eps), -self._clip, self._clip)

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Return ``(applied command, state)`` for one env observation (1-D, the env's layout)."""
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim != 1:
            raise ValueError(f"ResidualController drives one env; got an observation of shape {obs.shape}")
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.reset()
        self.core.observe(obs)
        bad = False
        if self._k % self.core.n_hold == 0:
            feats = self.normalize(self.core.features(obs)[None, :])
            a, _ = self.model.predict(feats, deterministic=deterministic)
            bad = not self.core.decide(np.asarray(a).reshape(-1))  # non-finite: the base command
        self._k += 1
        u, res = self.core.command()
        self._log["u_base"].append(self.core.u_base.copy())
        self._log["residual"].append(res)
        self._log["u_applied"].append(u)
        self._log["residual_nonfinite"].append(np.full(self.n_actuators, float(bad)))
        return u, state

    def counts(self) -> dict[str, int]:
        """Events of the episode so far.

        ``residual_nonfinite``: decisions whose policy output was not finite (the base command was
        applied for their hold).
        """
        return {"residual_nonfinite": int(self.core.n_nonfinite)}

    @property
    def n_features(self) -> int:
        """Length of the policy's input."""
        return n_features(self.n_actuators, self.config.residual.include_pressures)

    def log(self) -> dict[str, NDArray[np.float64]]:
        """Per-step base, residual and applied commands (normalized), ``{name: (T, n_actuators)}``."""
        return {k: np.asarray(v, dtype=float).reshape(-1, self.n_actuators) for k, v in self._log.items()}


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
    from agents.base import CONFIG_DIR, REGISTRY

    model, vn, cfg = resolve_paths(path)
    res = from_dict(load_yaml(cfg)).residual
    base_cfg = [CONFIG_DIR / REGISTRY[res.base].config_file] if res.base in REGISTRY else []
    if isinstance(res.base_config, str):
        base_cfg.append(resolve_base_config(res.base_config, res.base)[0])
    return [model, *([vn] if vn is not None else []), cfg, *base_cfg]


#: The ``residual`` scheme of the entry-point group ``ehagym.controller_schemes``.
RESIDUAL_SCHEME = ControllerScheme(load_residual_controller, model_files,
                                   doc="a residual RL policy on its analytic base controller (ehagym train)")
