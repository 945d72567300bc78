"""``ehagym train``: residual SAC / TD3 / PPO (or pure RL) on randomized ``ehagym/HydraulicArm-v0``.

Run folder (``train.out``)::

    config.yaml            the resolved config (after --set)
    model.zip              the final model          vecnormalize.pkl  its VecNormalize statistics
    best/best_model.zip    best on the held-out eval seeds, with best/vecnormalize.pkl
    checkpoints/           rl_model_<n>_steps.zip + rl_model_vecnormalize_<n>_steps.pkl
                           + rl_model_replay_buffer_<n>_steps.pkl (off-policy)
                           + rl_model_times_<n>_steps.json (time spent so far), for --resume
    eval/evaluations.npz   EvalCallback's record     monitor/  VecMonitor CSV of the training envs
    tb/                    TensorBoard logs          learning_curve.png, train_info.json

One run at a time per folder (:func:`ehagym.evaluation.lock.folder_lock`: a second ``train`` on a
busy folder is refused and names the holder). A fresh run refuses a folder that already holds a
run (``--overwrite`` deletes that run first).
``--resume CHECKPOINT`` reads and checks the checkpoint, its VecNormalize statistics and (off-policy)
its replay buffer, the monitor CSV and ``eval/evaluations.npz`` before it writes anything; a missing
statistics or buffer file is an error unless ``--allow-missing-stats``. The resumed run continues
the run's records: the monitor CSV and the evaluations are appended to (what a killed run recorded
after the checkpoint is dropped first, so each record is one contiguous history), the evaluation
and checkpoint schedules continue on the same step grid, and ``best/`` is replaced only by a model
that beats the best mean return stored in ``eval/evaluations.npz``. ``train_info.json`` gives this
run's and the whole run's decisions and times apart (``this_run``, ``whole_run``; the top-level
figures are the whole run's).

Examples
--------
::

    ehagym train --config configs/rl/residual_sac.yaml
    ehagym train --config configs/rl/residual_pi_sac.yaml --set train.total_timesteps=20000
    ehagym train --resume runs/residual_pi_sac/checkpoints/rl_model_40000_steps.zip
"""

from __future__ import annotations

import argparse
import functools
import inspect
import json
import os
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.residual.config import (
    CONFIG_DIR,
    ConfigError,
    TrainConfig,
    describe_error,
    load_config,
    require_rl,
)
from ehagym.evaluation.lock import folder_lock
from ehagym.evaluation.results import atomic_write_text
from ehagym.evaluation.seeds import RL_VALIDATION, check_disjoint, check_unregistered

__all__ = ["add_arguments", "build_model", "check_registry_disjoint", "init_residual_policy", "make_vec_envs",
           "plot_learning_curve", "run", "train"]

#: Monitor ``info_keywords`` of the training envs: episode mean |e| [mm] and the run's decision count
#: when the episode ended (``decisions``, what a resume cuts the record at).
INFO_KEYWORDS = ("mean_abs_error_mm", "decisions")

#: What a run folder holds (a fresh run refuses a folder with any of them unless ``overwrite``).
RUN_ITEMS = ("config.yaml", "model.zip", "vecnormalize.pkl", "best", "checkpoints", "eval", "monitor", "tb",
             "learning_curve.png", "train_info.json")


def _algo_class(algo: str) -> type:
    import stable_baselines3 as sb3

    return {"sac": sb3.SAC, "td3": sb3.TD3, "ppo": sb3.PPO}[algo]


def make_vec_envs(cfg: TrainConfig, out: Path | None) -> tuple[Any, Any]:
    """``VecNormalize(VecMonitor(make_vec_env))`` on the training seeds; the eval env on the held-out ones.

    Training env ``i`` draws its episodes from the training seeds in an order seeded
    ``train.seed + i``; the eval env goes through the held-out seeds in order. Both are
    :func:`agents.residual.vec.make_vec_env` (``train.batched``).

    Raises
    ------
    ValueError
        If the training and evaluation seeds overlap.
    """
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from agents.residual.vec import make_vec_env

    t = cfg.train
    train_seeds, eval_seeds = t.train_seed_set, t.eval_seed_list
    check_disjoint(train_seeds=train_seeds, eval_seeds=eval_seeds)
    check_registry_disjoint(train_seeds, eval_seeds)
    mon = None if out is None else out / "monitor"
    if mon is not None:
        mon.mkdir(parents=True, exist_ok=True)
    common = dict(base=cfg.residual.base, env_kwargs=cfg.env["kwargs"], residual_kwargs=cfg.residual)
    venv = make_vec_env(cfg.env["id"], t.n_envs, seed=t.seed, batched=t.batched, seeds=train_seeds, **common)
    venv = VecMonitor(_decision_stamp()(venv), None if mon is None else str(mon / "train"),
                      info_keywords=INFO_KEYWORDS)
    venv = VecNormalize(venv, norm_obs=t.normalize_obs, norm_reward=t.normalize_reward,
                        gamma=float(cfg.algo_kwargs.get("gamma", 0.99)))
    # the same wrappers as the training env (SB3 syncs the VecNormalize statistics wrapper by wrapper)
    eval_env = VecMonitor(_decision_stamp()(make_vec_env(cfg.env["id"], 1, seed=0, batched=t.batched,
                                                         seeds=eval_seeds, cycle=True, **common)))
    eval_env = VecNormalize(eval_env, training=False, norm_obs=t.normalize_obs, norm_reward=False)
    return venv, eval_env


@functools.cache
def _decision_stamp() -> type:
    """The ``VecEnvWrapper`` that writes the run's decision count into each finished episode's info."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class DecisionStamp(VecEnvWrapper):
        """``info["decisions"]``: decisions of all envs (``start`` + steps x envs) when an episode ends."""

        def __init__(self, venv: Any, start: int = 0) -> None:
            super().__init__(venv)
            self.decisions = int(start)

        def reset(self) -> Any:
            return self.venv.reset()

        def step_wait(self) -> Any:
            obs, rewards, dones, infos = self.venv.step_wait()
            self.decisions += self.num_envs
            for i in np.flatnonzero(dones):
                infos[i]["decisions"] = self.decisions
            return obs, rewards, dones, infos

    return DecisionStamp


def _find_wrapper(venv: Any, cls: type) -> Any:
    while not isinstance(venv, cls):
        venv = venv.venv
    return venv


def check_registry_disjoint(train_seeds: Any, validation_seeds: Any = ()) -> None:
    """Raise :class:`ValueError` if training or validation seeds are evaluation seeds.

    Training seeds must stay out of every entry of
    :data:`ehagym.evaluation.seeds.EVALUATION_SEEDS`; validation seeds (EvalCallback's, and those
    the committed model is chosen on) out of every entry but
    :data:`ehagym.evaluation.seeds.RL_VALIDATION`.
    """
    check_unregistered(**{"training seeds": train_seeds})
    check_unregistered(allow=(RL_VALIDATION,), **{"validation seeds": validation_seeds})


def init_residual_policy(model: Any, cfg: TrainConfig) -> None:
    """Zero the actor's last mean layer (untrained deterministic action = 0) and set ``log_std``.

    SAC: ``actor.mu`` zeroed, ``actor.log_std`` a constant ``log_std_init``; TD3: the last linear layer
    of ``actor.mu`` zeroed (and copied to the target); PPO: ``action_net`` zeroed (``log_std_init``
    is passed to the policy).
    """
    import torch as th

    p = cfg.policy
    with th.no_grad():
        if cfg.algo == "sac":
            if p.zero_init_mean:
                model.actor.mu.weight.zero_()
                model.actor.mu.bias.zero_()
            model.actor.log_std.weight.zero_()
            model.actor.log_std.bias.fill_(p.log_std_init)
        elif cfg.algo == "td3":
            if p.zero_init_mean:
                last = [m for m in model.actor.mu if isinstance(m, th.nn.Linear)][-1]
                last.weight.zero_()
                last.bias.zero_()
                model.actor_target.load_state_dict(model.actor.state_dict())
        elif cfg.algo == "ppo":
            if p.zero_init_mean:
                model.policy.action_net.weight.zero_()
                model.policy.action_net.bias.zero_()


def _check_algo_kwargs(cls: type, kwargs: dict[str, Any]) -> None:
    sig = inspect.signature(cls.__init__)
    reserved = {"self", "policy", "env", "seed", "tensorboard_log", "policy_kwargs", "device", "verbose",
                "action_noise", "_init_setup_model"}
    valid = sorted(n for n in sig.parameters if n not in reserved)
    bad = sorted(set(kwargs) - set(valid))
    if bad:
        raise ConfigError(f"unknown algo_kwargs {bad} for {cls.__name__}; valid keys are {valid}")


def build_model(cfg: TrainConfig, venv: Any, tensorboard_log: str | None) -> Any:
    """The SB3 model of ``cfg`` on ``venv``, with :func:`init_residual_policy` applied."""
    cls = _algo_class(cfg.algo)
    _check_algo_kwargs(cls, cfg.algo_kwargs)
    arch = list(cfg.policy.net_arch)
    kwargs: dict[str, Any] = dict(cfg.algo_kwargs)
    if cfg.algo == "ppo":
        policy_kwargs = {"net_arch": {"pi": arch, "vf": arch}, "log_std_init": cfg.policy.log_std_init}
    else:
        policy_kwargs = {"net_arch": arch}
    if cfg.algo == "td3":
        from stable_baselines3.common.noise import NormalActionNoise

        n = venv.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), cfg.policy.action_noise * np.ones(n))
    model = cls("MlpPolicy", venv, seed=cfg.train.seed, tensorboard_log=tensorboard_log,
                policy_kwargs=policy_kwargs, device="cpu", verbose=0, **kwargs)
    init_residual_policy(model, cfg)
    return model


@dataclass
class _History:
    """What a resumed run continues: the run's records up to its checkpoint and the time spent on them.

    A fresh run is the empty history (``start`` 0, nothing recorded, no time spent).
    """

    start: int = 0  # decisions at the checkpoint
    eval_timesteps: list[int] = field(default_factory=list)
    eval_results: list[list[float]] = field(default_factory=list)
    eval_lengths: list[list[int]] = field(default_factory=list)
    eval_dropped: int = 0  # evaluations after the checkpoint (a killed run's), dropped
    best_mean_reward: float = -np.inf  # of the model in best/ (-inf: none stored)
    monitor_text: str | None = None  # the monitor CSV cut at the checkpoint (None: no file to append to)
    monitor_t_start: float | None = None
    monitor_dropped: int = 0
    wall_time_s: float | None = 0.0  # whole-run time up to the checkpoint (None: unknown)
    cpu_time_s: float | None = 0.0


class _Clock:
    """Wall and CPU time of this run, and of the whole run (``history``'s time before this run added)."""

    def __init__(self, history: _History) -> None:
        self.history = history
        self.t0, self.c0 = time.perf_counter(), time.process_time()

    def this_run(self) -> tuple[float, float]:
        return time.perf_counter() - self.t0, time.process_time() - self.c0

    def whole_run(self) -> tuple[float | None, float | None]:
        wall, cpu = self.this_run()
        h = self.history
        return (None if h.wall_time_s is None else h.wall_time_s + wall,
                None if h.cpu_time_s is None else h.cpu_time_s + cpu)


def _callbacks(cfg: TrainConfig, eval_env: Any, out: Path, history: _History, clock: _Clock) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

    class SaveVecNormalize(BaseCallback):
        """Save the training VecNormalize beside the new best model."""

        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                vn.save(str(out / "best" / "vecnormalize.pkl"))
            return True

    class LogTracking(BaseCallback):
        """Log the finished training episodes' mean |e| [mm] to TensorBoard."""

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    self.logger.record_mean("rollout/ep_mean_abs_error_mm", float(info["mean_abs_error_mm"]))
            return True

    class Checkpoint(CheckpointCallback):
        """SB3's checkpoint, then ``<prefix>_times_<n>_steps.json``: the whole run's time up to it."""

        def _on_step(self) -> bool:
            go = super()._on_step()
            if self.n_calls % self.save_freq == 0:
                wall, cpu = clock.whole_run()
                atomic_write_text(self._checkpoint_path("times_", extension="json"),
                                  json.dumps({"num_timesteps": int(self.num_timesteps), "wall_time_s": wall,
                                              "cpu_time_s": cpu}))
            return go

    t = cfg.train
    n = t.n_envs
    ev = EvalCallback(eval_env, eval_freq=max(t.eval_freq // n, 1), n_eval_episodes=t.eval_episodes,
                      best_model_save_path=str(out / "best"), log_path=str(out / "eval"), deterministic=True,
                      callback_on_new_best=SaveVecNormalize(), verbose=0)
    ck = Checkpoint(save_freq=max(t.checkpoint_freq // n, 1), save_path=str(out / "checkpoints"),
                    name_prefix="rl_model", save_replay_buffer=cfg.algo != "ppo", save_vecnormalize=True)
    # the history goes on: its evaluations, its best, and the step grid of both schedules
    # (SB3 counts a callback's calls, one per step of all envs, from 0 in every learn())
    ev.evaluations_timesteps = list(history.eval_timesteps)
    ev.evaluations_results = [list(r) for r in history.eval_results]
    ev.evaluations_length = [list(r) for r in history.eval_lengths]
    ev.best_mean_reward = history.best_mean_reward
    ev.n_calls = ck.n_calls = history.start // n
    return [ev, ck, LogTracking()]



def plot_learning_curve(out: Path) -> Path | None:
    """``learning_curve.png``: held-out eval reward and the training episodes' mean |e| vs steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ev = out / "eval" / "evaluations.npz"
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    if ev.is_file():
        d = np.load(ev)
        r = d["results"]
        axes[0].plot(d["timesteps"], r.mean(axis=1), "o-", label="held-out seeds (deterministic)")
        axes[0].fill_between(d["timesteps"], r.min(axis=1), r.max(axis=1), alpha=0.25, label="min-max")
    axes[0].set_xlabel("decisions (policy steps)")
    axes[0].set_ylabel("episode return")
    axes[0].legend(fontsize=8)
    rows = []
    for f in sorted((out / "monitor").glob("*.monitor.csv")):
        lines = f.read_text(encoding="utf-8").splitlines()[1:]
        if len(lines) < 2:
            continue
        head = lines[0].split(",")
        for line in lines[1:]:
            v = dict(zip(head, line.split(","), strict=False))
            rows.append((float(v["t"]), float(v["mean_abs_error_mm"]), int(v["l"])))
    if rows:
        rows.sort()
        steps = np.cumsum([r[2] for r in rows])  # decisions of all envs, in the order episodes ended
        err = np.array([r[1] for r in rows])
        k = max(1, len(err) // 20)
        smooth = np.convolve(err, np.ones(k) / k, mode="valid")
        axes[1].plot(steps, err, ".", alpha=0.3, label="training episodes")
        axes[1].plot(steps[k - 1:], smooth, "-", label=f"running mean ({k})")
        axes[1].set_yscale("log")
    axes[1].set_xlabel("decisions (all envs; episodes in the order they ended)")
    for ax in axes:
        ax.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
    axes[1].set_ylabel("episode mean |e| [mm]")
    axes[1].legend(fontsize=8)
    fig.suptitle(out.name)
    fig.tight_layout()
    path = out / "learning_curve.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _checkpoint_files(ckpt: Path, off_policy: bool, allow_missing: bool
                      ) -> tuple[Path | None, Path | None, Path | None]:
    """VecNormalize, replay buffer and times files of checkpoint ``ckpt``.

    A file that is not there is ``None`` when ``allow_missing``; the replay buffer is ``None`` for
    an on-policy algorithm; the times file is ``None`` when it is not there.

    Raises
    ------
    FileNotFoundError
        If ``ckpt`` does not exist, or its VecNormalize statistics or (``off_policy``) its replay
        buffer do not and ``allow_missing`` is false.
    """
    if not ckpt.is_file():
        raise FileNotFoundError(f"checkpoint {str(ckpt)!r} does not exist")
    m = re.fullmatch(r"(.*)_(\d+)_steps\.zip", ckpt.name)
    if m is None:  # a final model.zip or best/best_model.zip: statistics beside it, no buffer saved
        vn, rb, tm = ckpt.parent / "vecnormalize.pkl", ckpt.parent / "replay_buffer.pkl", None
    else:
        prefix, n = m.groups()
        vn = ckpt.parent / f"{prefix}_vecnormalize_{n}_steps.pkl"
        rb = ckpt.parent / f"{prefix}_replay_buffer_{n}_steps.pkl"
        tm = ckpt.parent / f"{prefix}_times_{n}_steps.json"
    if not off_policy:
        rb = None
    missing = [p for p in (vn, rb) if p is not None and not p.is_file()]
    if missing and not allow_missing:
        what = " and ".join(f"{'VecNormalize statistics' if p == vn else 'replay buffer'} {str(p)!r}"
                            for p in missing)
        raise FileNotFoundError(f"--resume {ckpt}: the {what} of this checkpoint does not exist; pass "
                                "--allow-missing-stats to go on with fresh statistics / an empty buffer")
    return (vn if vn.is_file() else None, rb if rb is not None and rb.is_file() else None,
            tm if tm is not None and tm.is_file() else None)


def _read_times(path: Path | None, out: Path, start: int) -> tuple[float | None, float | None]:
    """Whole-run wall and CPU time up to the checkpoint at ``start`` decisions (``None``: unknown)."""
    source = path
    if source is None:  # a final model: the run's train_info.json, if it describes that model
        info = out / "train_info.json"
        source = info if info.is_file() else None
    if source is None:
        return None, None
    try:
        d = json.loads(source.read_text(encoding="utf-8"))
        if int(d["num_timesteps"]) != start:
            if path is None:
                return None, None
            raise ValueError(f"num_timesteps {d['num_timesteps']} is not the checkpoint's {start}")
        wall, cpu = d["wall_time_s"], d["cpu_time_s"]
        return (None if wall is None else float(wall)), (None if cpu is None else float(cpu))
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{source}: not a readable record of the run's time "
                         f"({describe_error(err)})") from err


def _read_evaluations(path: Path, h: _History, n_episodes: int, has_best: bool) -> None:
    """Load ``eval/evaluations.npz`` into ``h`` (cut at ``h.start``) and the best mean return of ``best/``."""
    if not path.is_file():
        return
    try:
        with np.load(path) as d:
            ts, res, lens = (np.asarray(d[k]) for k in ("timesteps", "results", "ep_lengths"))
    except Exception as err:
        raise ValueError(f"{path}: not a readable evaluations file ({describe_error(err)})") from err
    if not (ts.ndim == 1 and res.ndim == 2 and len(res) == len(ts) and lens.shape == res.shape):
        raise ValueError(f"{path}: not an evaluations file (timesteps {ts.shape}, results {res.shape}, "
                         f"ep_lengths {lens.shape})")
    if len(res) and res.shape[1] != n_episodes:
        raise ValueError(f"{path} holds {res.shape[1]} episodes per evaluation; train.eval_episodes is "
                         f"{n_episodes}")
    if has_best and len(res):
        h.best_mean_reward = float(res.mean(axis=1).max())
    keep = ts <= h.start
    h.eval_timesteps = [int(x) for x in ts[keep]]
    h.eval_results = res[keep].tolist()
    h.eval_lengths = lens[keep].astype(int).tolist()
    h.eval_dropped = int((~keep).sum())


def _read_monitor(path: Path, h: _History) -> None:
    """Load the training monitor CSV into ``h``, cut after the rows of episodes that ended by ``h.start``.

    ``h.monitor_text`` is the file as it is to be continued; ``h.monitor_dropped`` counts the rows
    cut (those of a killed run after its checkpoint, and a row torn by the kill).
    """
    if not path.is_file():
        return
    raw = path.read_text(encoding="utf-8")
    lines = raw.splitlines(keepends=True)
    try:
        h.monitor_t_start = float(json.loads(lines[0][1:])["t_start"])
        head = lines[1].rstrip("\r\n").split(",")
    except (IndexError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a monitor CSV ({describe_error(err)})") from err
    want = ["r", "l", "t", *INFO_KEYWORDS]
    rows = lines[2:]
    if rows and not rows[-1].endswith("\n"):  # torn by a kill
        rows.pop()
        h.monitor_dropped += 1
    changed = bool(h.monitor_dropped)
    if head == want[:-1]:  # a record from before the decisions column: its rows kept, the column added
        lines[1] = ",".join(want) + "\r\n"
        rows = [row.rstrip("\r\n") + ",\r\n" for row in rows]
        head, changed = want, True
    if head != want:
        raise ValueError(f"{path}: columns {head}, expected {want}")
    i = head.index("decisions")
    kept = []
    for row in rows:
        cells = row.rstrip("\r\n").split(",")
        try:
            keep = len(cells) == len(head) and (cells[i] == "" or int(float(cells[i])) <= h.start)
        except ValueError:  # not a row this writer wrote
            keep = False
        if keep:
            kept.append(row)
        else:
            h.monitor_dropped += 1
            changed = True
    h.monitor_text = "".join([lines[0], lines[1], *kept]) if changed else raw


def _load_resume(cfg: TrainConfig, out: Path, ckpt: Path, allow_missing: bool, venv: Any, tb: str
                 ) -> tuple[Any, Any, _History]:
    """Load and check everything a resume needs, writing nothing; return ``(model, venv, history)``.

    Raises
    ------
    FileNotFoundError
        See :func:`_checkpoint_files`.
    ValueError
        A file that cannot be read (named), or a checkpoint already at ``train.total_timesteps``.
    """
    from stable_baselines3.common.vec_env import VecNormalize

    vn, rb, tm = _checkpoint_files(ckpt, cfg.algo != "ppo", allow_missing)
    if vn is not None:
        try:
            venv = VecNormalize.load(str(vn), venv.venv)
        except Exception as err:
            raise ValueError(f"{vn}: not readable VecNormalize statistics for this env "
                             f"({describe_error(err)})") from err
    try:
        model = _algo_class(cfg.algo).load(str(ckpt), env=venv, device="cpu", tensorboard_log=tb)
    except Exception as err:
        raise ValueError(f"{ckpt}: not a readable {cfg.algo.upper()} checkpoint for this env "
                         f"({describe_error(err)})") from err
    if rb is not None:
        try:
            model.load_replay_buffer(str(rb))
        except Exception as err:
            raise ValueError(f"{rb}: not a readable replay buffer ({describe_error(err)})") from err
    h = _History(start=int(model.num_timesteps))
    if h.start >= cfg.train.total_timesteps:
        raise ValueError(f"checkpoint {ckpt} is at {h.start} steps, already >= "
                         f"train.total_timesteps={cfg.train.total_timesteps}")
    if h.start % cfg.train.n_envs:
        raise ValueError(f"checkpoint {ckpt} is at {h.start} steps, not a multiple of train.n_envs="
                         f"{cfg.train.n_envs}")
    h.wall_time_s, h.cpu_time_s = _read_times(tm, out, h.start)
    _read_evaluations(out / "eval" / "evaluations.npz", h, cfg.train.eval_episodes,
                      (out / "best" / "best_model.zip").is_file())
    _read_monitor(out / "monitor" / "train.monitor.csv", h)
    return model, venv, h


def _run_items(out: Path) -> list[str]:
    return [n for n in RUN_ITEMS if (out / n).exists()] if out.is_dir() else []


def _check_out(out: Path, resume: bool, overwrite: bool) -> None:
    """Refuse an ``out`` that is a file, or (a fresh run without ``overwrite``) that holds a run."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"train.out {str(out)!r} is a file, not a folder")
    found = _run_items(out)
    if found and not resume and not overwrite:
        raise ValueError(f"train.out {str(out)!r} holds a training run ({', '.join(found)}): pass --resume "
                         "CHECKPOINT to continue it, --overwrite to replace it, or choose another train.out")


def _save_atomic(save: Any, path: Path) -> None:
    """``save(tmp)`` to a temporary file beside ``path``, then rename it to ``path``."""
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    save(str(tmp))
    os.replace(tmp, path)


def _open_monitor(venv: Any, out: Path, cfg: TrainConfig, h: _History) -> None:
    """Start the training monitor's CSV (``monitor/train.monitor.csv``): a new one, or ``h``'s continued."""
    from stable_baselines3.common.monitor import ResultsWriter
    from stable_baselines3.common.vec_env import VecMonitor

    mon = _find_wrapper(venv, VecMonitor)
    path = out / "monitor" / "train.monitor.csv"
    if h.monitor_text is not None:
        if h.monitor_text != path.read_text(encoding="utf-8"):
            atomic_write_text(path, h.monitor_text)
        mon.t_start = h.monitor_t_start  # "t" goes on from the run's start
    header = {"t_start": mon.t_start, "env_id": str(cfg.env["id"])}
    mon.results_writer = ResultsWriter(str(path), header=header, extra_keys=INFO_KEYWORDS,
                                       override_existing=h.monitor_text is None)
    _find_wrapper(venv, _decision_stamp()).decisions = h.start


def _rate(n: int, s: float | None) -> float | None:
    return n / s if s else None


def train(cfg: TrainConfig, resume: str | Path | None = None, progress: bool = False, *,
          overwrite: bool = False, allow_missing_stats: bool = False) -> dict[str, Any]:
    """Train (or resume) the run of ``cfg``; return paths, timings and the final evaluation.

    Parameters
    ----------
    cfg : TrainConfig
        Validated config.
    resume : path, optional
        A checkpoint zip (``checkpoints/rl_model_<n>_steps.zip``) to continue from, with its
        VecNormalize statistics and (off-policy) replay buffer beside it.
    progress : bool
        Show SB3's progress bar.
    overwrite : bool
        A fresh run into a folder that holds a run deletes that run first (else it is refused).
    allow_missing_stats : bool
        Resume although the checkpoint's VecNormalize statistics or replay buffer are missing
        (fresh statistics, an empty buffer).

    Raises
    ------
    FileNotFoundError
        A missing checkpoint, or its missing statistics or buffer (without ``allow_missing_stats``).
    ValueError
        ``train.out`` is a file or (fresh, without ``overwrite``) holds a run; a resume file that cannot
        be read (named); a checkpoint already at ``train.total_timesteps``.
    """
    require_rl("ehagym train")
    import torch as th
    from stable_baselines3.common.vec_env import VecNormalize

    out = Path(cfg.train.out)
    ckpt = None if resume is None else Path(resume)
    _check_out(out, ckpt is not None, overwrite)
    if ckpt is not None:
        _checkpoint_files(ckpt, cfg.algo != "ppo", allow_missing_stats)
    with folder_lock(out, "ehagym train"):
        _check_out(out, ckpt is not None, overwrite)  # again, now that no other run can change it
        th.set_num_threads(cfg.train.torch_threads)
        venv, eval_env = make_vec_envs(cfg, None)
        try:
            tb = str(out / "tb")
            if ckpt is not None:
                model, venv, history = _load_resume(cfg, out, ckpt, allow_missing_stats, venv, tb)
            else:
                model, history = build_model(cfg, venv, tb), _History()
            # everything is read and checked: from here on the run folder is written
            for name in [] if ckpt is not None else _run_items(out):
                item = out / name
                shutil.rmtree(item) if item.is_dir() else item.unlink()
            out.mkdir(parents=True, exist_ok=True)
            cfg.dump(out / "config.yaml")
            _open_monitor(venv, out, cfg, history)
            if history.eval_dropped:
                h = history
                _save_atomic(lambda p: np.savez(p, timesteps=h.eval_timesteps, results=h.eval_results,
                                                ep_lengths=h.eval_lengths), out / "eval" / "evaluations.npz")
            clock = _Clock(history)
            callbacks = _callbacks(cfg, eval_env, out, history, clock)
            model.learn(total_timesteps=cfg.train.total_timesteps - history.start, callback=callbacks,
                        reset_num_timesteps=ckpt is None, tb_log_name=cfg.algo, progress_bar=progress)
            wall, cpu = clock.this_run()
            whole_wall, whole_cpu = clock.whole_run()
            _save_atomic(model.save, out / "model.zip")
            vn = model.get_vec_normalize_env()
            assert isinstance(vn, VecNormalize)
            _save_atomic(vn.save, out / "vecnormalize.pkl")
            curve = plot_learning_curve(out)
            n = int(model.num_timesteps)
            n_run = n - history.start
            best = callbacks[0].best_mean_reward
            info: dict[str, Any] = {
                "algo": cfg.algo, "num_timesteps": n, "wall_time_s": whole_wall, "cpu_time_s": whole_cpu,
                "resumed_from": None if resume is None else str(resume),
                "torch_threads": cfg.train.torch_threads,
                "env_steps": n * int(venv.get_attr("n_hold")[0]),
                "n_envs": cfg.train.n_envs, "batched": cfg.train.batched,
                "decisions_per_s": _rate(n, whole_wall), "decisions_per_cpu_s": _rate(n, whole_cpu),
                "this_run": {"start_timesteps": history.start, "decisions": n_run, "wall_time_s": wall,
                             "cpu_time_s": cpu, "decisions_per_s": _rate(n_run, wall),
                             "decisions_per_cpu_s": _rate(n_run, cpu),
                             "dropped_after_checkpoint": {"evaluations": history.eval_dropped,
                                                          "monitor_rows": history.monitor_dropped}},
                "whole_run": {"decisions": n, "wall_time_s": whole_wall, "cpu_time_s": whole_cpu,
                              "decisions_per_s": _rate(n, whole_wall),
                              "decisions_per_cpu_s": _rate(n, whole_cpu)},
                "best": {"mean_return": None if not np.isfinite(best) else float(best),
                         "replaced_this_run": bool(best > history.best_mean_reward)},
            }
            ev = out / "eval" / "evaluations.npz"
            if ev.is_file():
                with np.load(ev) as d:
                    info["eval"] = {"timesteps": d["timesteps"].tolist(),
                                    "mean_return": d["results"].mean(1).tolist()}
            atomic_write_text(out / "train_info.json", json.dumps(info, indent=1))
        finally:
            venv.close()
            eval_env.close()
    return {"out": str(out), "model": str(out / "model.zip"), "vecnormalize": str(out / "vecnormalize.pkl"),
            "learning_curve": None if curve is None else str(curve), **info}


# ---- CLI ----------------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``ehagym train``."""
    p.add_argument("--config", default=None,
                   help=f"training config YAML (default: {CONFIG_DIR / 'residual_sac.yaml'}, or the "
                        "config.yaml of the --resume run)")
    p.add_argument("--resume", default=None, metavar="CHECKPOINT",
                   help="continue from a checkpoint zip (its VecNormalize and replay buffer are loaded)")
    p.add_argument("--allow-missing-stats", action="store_true",
                   help="with --resume: go on with fresh VecNormalize statistics / an empty replay buffer "
                        "when the checkpoint's are missing")
    p.add_argument("--overwrite", action="store_true",
                   help="a fresh run into a folder that holds a run deletes that run first")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. train.total_timesteps=20000 (repeatable)")
    p.add_argument("--progress", action="store_true", help="show a progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``ehagym train``."""
    require_rl("ehagym train")
    config = args.config
    if args.resume is not None and not Path(args.resume).is_file():
        raise FileNotFoundError(f"checkpoint {args.resume!r} does not exist")
    if config is None:
        if args.resume is not None:
            here = Path(args.resume).resolve().parent
            found = [d / "config.yaml" for d in (here, here.parent) if (d / "config.yaml").is_file()]
            if not found:
                raise FileNotFoundError(f"no config.yaml beside {args.resume}; pass --config")
            config = found[0]
        else:
            config = CONFIG_DIR / "residual_sac.yaml"
    cfg = load_config(config, args.overrides)
    res = train(cfg, resume=args.resume, progress=args.progress, overwrite=args.overwrite,
                allow_missing_stats=args.allow_missing_stats)
    this = res["this_run"]
    total = f" ({res['num_timesteps']} in all)" if this["start_timesteps"] else ""
    print(f"trained {res['algo']} for {this['decisions']} decisions{total} in {this['wall_time_s']:.0f} s")
    for k in ("model", "vecnormalize", "learning_curve"):
        print(f"wrote {k}: {res[k]}")
    return 0
