"""``ehagym train``: residual SAC / TD3 / PPO (or pure RL) on randomized ``ehagym/HydraulicArm-v0``.

Run folder (``train.out``)::

    config.yaml            the resolved config (after --set)
    model.zip              the final model          vecnormalize.pkl  its VecNormalize statistics
    best/best_model.zip    best on the held-out eval seeds, with best/vecnormalize.pkl
    checkpoints/           rl_model_<n>_steps.zip + rl_model_vecnormalize_<n>_steps.pkl
                           + rl_model_replay_buffer_<n>_steps.pkl (off-policy), for --resume
    eval/evaluations.npz   EvalCallback's record     monitor/  VecMonitor CSV of the training envs
    tb/                    TensorBoard logs          learning_curve.png, train_info.json

Examples
--------
::

    ehagym train --config configs/rl/residual_sac.yaml
    ehagym train --config configs/rl/residual_pi_sac.yaml --set train.total_timesteps=20000
    ehagym train --resume runs/residual_pi_sac/checkpoints/rl_model_40000_steps.zip
"""

from __future__ import annotations

import argparse
import inspect
import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.residual.config import CONFIG_DIR, ConfigError, TrainConfig, load_config
from agents.residual.vec import make_vec_env
from agents.residual.wrapper import check_disjoint

__all__ = ["add_arguments", "build_model", "check_registry_disjoint", "init_residual_policy", "make_vec_envs",
           "plot_learning_curve", "run", "train"]

#: Monitor ``info_keywords`` of the training envs (episode mean |e| in mm).
INFO_KEYWORDS = ("mean_abs_error_mm",)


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

    t = cfg.train
    train_seeds, eval_seeds = t.train_seed_set, t.eval_seed_list
    check_disjoint(train_seeds=train_seeds, eval_seeds=eval_seeds)
    check_registry_disjoint(train_seeds, eval_seeds)
    mon = None if out is None else out / "monitor"
    if mon is not None:
        mon.mkdir(parents=True, exist_ok=True)
    common = dict(base=cfg.residual.base, env_kwargs=cfg.env["kwargs"], residual_kwargs=cfg.residual)
    venv = make_vec_env(cfg.env["id"], t.n_envs, seed=t.seed, batched=t.batched, seeds=train_seeds, **common)
    venv = VecMonitor(venv, None if mon is None else str(mon / "train"), info_keywords=INFO_KEYWORDS)
    venv = VecNormalize(venv, norm_obs=t.normalize_obs, norm_reward=t.normalize_reward,
                        gamma=float(cfg.algo_kwargs.get("gamma", 0.99)))
    eval_env = VecMonitor(make_vec_env(cfg.env["id"], 1, seed=0, batched=t.batched, seeds=eval_seeds,
                                       cycle=True, **common))
    eval_env = VecNormalize(eval_env, training=False, norm_obs=t.normalize_obs, norm_reward=False)
    return venv, eval_env


def check_registry_disjoint(train_seeds: Any, validation_seeds: Any = ()) -> None:
    """Raise :class:`ValueError` if training or validation seeds are evaluation seeds.

    Training seeds must stay out of every entry of
    :data:`ehagym.evaluation.tune.EVALUATION_SEEDS`; validation seeds (EvalCallback's, and those
    the committed model is chosen on) out of every entry but
    :data:`ehagym.evaluation.tune.RL_VALIDATION`.
    """
    from ehagym.evaluation.tune import EVALUATION_SEEDS, RL_VALIDATION

    for name, seeds in EVALUATION_SEEDS.items():
        check_disjoint(**{"training seeds": train_seeds, f"evaluation seeds {name!r}": seeds})
        if name != RL_VALIDATION and len(validation_seeds):
            check_disjoint(**{"validation seeds": list(validation_seeds),
                              f"evaluation seeds {name!r}": seeds})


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


def _callbacks(cfg: TrainConfig, eval_env: Any, out: Path) -> list[Any]:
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

    t = cfg.train
    n = t.n_envs
    return [
        EvalCallback(eval_env, eval_freq=max(t.eval_freq // n, 1), n_eval_episodes=t.eval_episodes,
                     best_model_save_path=str(out / "best"), log_path=str(out / "eval"), deterministic=True,
                     callback_on_new_best=SaveVecNormalize(), verbose=0),
        CheckpointCallback(save_freq=max(t.checkpoint_freq // n, 1), save_path=str(out / "checkpoints"),
                           name_prefix="rl_model", save_replay_buffer=cfg.algo != "ppo",
                           save_vecnormalize=True),
        LogTracking(),
    ]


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


def _checkpoint_files(ckpt: Path) -> tuple[Path, Path | None, Path | None]:
    m = re.fullmatch(r"(.*)_(\d+)_steps\.zip", ckpt.name)
    if m is None:
        vn = ckpt.parent / "vecnormalize.pkl"
        return ckpt, vn if vn.is_file() else None, None
    prefix, n = m.groups()
    vn = ckpt.parent / f"{prefix}_vecnormalize_{n}_steps.pkl"
    rb = ckpt.parent / f"{prefix}_replay_buffer_{n}_steps.pkl"
    return ckpt, vn if vn.is_file() else None, rb if rb.is_file() else None


def train(cfg: TrainConfig, resume: str | Path | None = None, progress: bool = False) -> dict[str, Any]:
    """Train (or resume) the run of ``cfg``; return paths, timings and the final evaluation.

    Parameters
    ----------
    cfg : TrainConfig
        Validated config.
    resume : path, optional
        A checkpoint zip (``checkpoints/rl_model_<n>_steps.zip``) to continue from; its
        VecNormalize statistics and replay buffer are loaded when they exist beside it.
    progress : bool
        Show SB3's progress bar.
    """
    import torch as th
    from stable_baselines3.common.vec_env import VecNormalize

    th.set_num_threads(cfg.train.torch_threads)
    out = Path(cfg.train.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg.dump(out / "config.yaml")
    venv, eval_env = make_vec_envs(cfg, out)
    tb = str(out / "tb")
    if resume is not None:
        ckpt, vn, rb = _checkpoint_files(Path(resume))
        if not ckpt.is_file():
            raise FileNotFoundError(f"checkpoint {str(ckpt)!r} does not exist")
        if vn is not None:
            venv = VecNormalize.load(str(vn), venv.venv)
        model = _algo_class(cfg.algo).load(str(ckpt), env=venv, device="cpu", tensorboard_log=tb)
        if rb is not None and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(str(rb))
        remaining = cfg.train.total_timesteps - int(model.num_timesteps)
        if remaining <= 0:
            raise ValueError(f"checkpoint {ckpt} is at {model.num_timesteps} steps, already >= "
                             f"train.total_timesteps={cfg.train.total_timesteps}")
        reset = False
    else:
        model = build_model(cfg, venv, tb)
        remaining = cfg.train.total_timesteps
        reset = True
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=remaining, callback=_callbacks(cfg, eval_env, out),
                reset_num_timesteps=reset, tb_log_name=cfg.algo, progress_bar=progress)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    model.save(str(out / "model.zip"))
    venv.save(str(out / "vecnormalize.pkl"))
    curve = plot_learning_curve(out)
    info = {
        "algo": cfg.algo, "num_timesteps": int(model.num_timesteps), "wall_time_s": wall, "cpu_time_s": cpu,
        "resumed_from": None if resume is None else str(resume), "torch_threads": cfg.train.torch_threads,
        "env_steps": int(model.num_timesteps) * int(venv.get_attr("n_hold")[0]),
        "n_envs": cfg.train.n_envs, "batched": cfg.train.batched,
        "decisions_per_s": int(model.num_timesteps) / wall if wall > 0 else None,
        "decisions_per_cpu_s": int(model.num_timesteps) / cpu if cpu > 0 else None,
    }
    ev = out / "eval" / "evaluations.npz"
    if ev.is_file():
        d = np.load(ev)
        info["eval"] = {"timesteps": d["timesteps"].tolist(), "mean_return": d["results"].mean(1).tolist()}
    (out / "train_info.json").write_text(json.dumps(info, indent=1), encoding="utf-8")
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
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. train.total_timesteps=20000 (repeatable)")
    p.add_argument("--progress", action="store_true", help="show a progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``ehagym train``."""
    config = args.config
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
    res = train(cfg, resume=args.resume, progress=args.progress)
    print(f"trained {res['algo']} for {res['num_timesteps']} decisions in {res['wall_time_s']:.0f} s")
    for k in ("model", "vecnormalize", "learning_curve"):
        print(f"wrote {k}: {res[k]}")
    return 0
