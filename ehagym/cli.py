r"""The ``ehagym`` command line (``python -m ehagym``): evaluate, reproduce, tune, train, bench.

Examples
--------
Randomized benchmark (100 episodes, all controllers, summary table and box plots)::

    ehagym evaluate --env ehagym/HydraulicArm-v0 \\
        --controllers pi,qlf_dob,qlf_dob_matched,blf_dsc,blf_dsc_paper \\
        --episodes 100 --seed 0 --out results/benchmark --workers 8

The paper's experiment in simulation (Table II, Figs. 5-10)::

    ehagym reproduce --out results/reproduce

Overrides of any configuration value, ``--set key=value`` (repeatable):

* ``env.<kwarg>=value`` -- an env keyword argument (the fields of its scenario spec,
  :mod:`ehagym.spec`; dotted deeper keys build nested mappings);
* ``<controller>.<key>=value`` -- a key of that controller's config;
* ``eval.transient=value`` / ``eval.t_end=value`` -- the metric window [s].

Values are parsed as int, float, then YAML (``true``, ``[1, 2]``, ``null``), else kept as text. Every
command (``evaluate``, ``reproduce``, ``tune``, ``train``) parses ``--set`` with
:func:`ehagym.spec.parse_overrides`: the same errors, with the valid sections and keys listed.

Adding a subcommand
-------------------
A subcommand is a :class:`ehagym.registry.Command` (its help, ``add_arguments(parser)`` and
``run(args) -> int``). ehagym's own are :data:`COMMANDS`; another package registers its own under
the entry-point group ``ehagym.commands`` (``agents`` provides ``train`` so). Only the command
being run builds its arguments, and a :meth:`~ehagym.registry.Command.deferred` command imports
its module only then, so ``ehagym --help`` never imports torch or SB3.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from ehagym import registry
from ehagym.envs.registration import env_kwarg_names
from ehagym.physics.params import SpecError
from ehagym.registry import Command

__all__ = ["COMMANDS", "CLIError", "apply_overrides", "build_parser", "main", "parse_value"]


#: A user error on the command line (reported without a traceback, exit status 2): the package's
#: one settings error.
CLIError = SpecError

#: Keys of the ``eval`` section of ``--set``.
EVAL_KEYS = ("transient", "t_end")


def apply_overrides(
    items: Sequence[str], controllers: Sequence[str], env_id: str | None = None
) -> tuple[dict[str, Any], dict[str, dict[str, Any]], dict[str, Any]]:
    """Split ``--set`` overrides into env kwargs, controller configs and evaluation options.

    Parameters
    ----------
    items : sequence of str
        ``section.key=value`` strings (parsed by :func:`ehagym.spec.parse_overrides`).
    controllers : sequence of str
        Labels of the evaluated controllers (valid sections besides ``env`` and ``eval``).
    env_id : str, optional
        The env the ``env`` section is for: its keys are checked against its scenario spec.

    Returns
    -------
    (dict, dict, dict)
        ``env_kwargs``, ``{controller: config}``, ``{"transient": ..., "t_end": ...}``.

    Raises
    ------
    SpecError
        On a malformed item or an unknown section or key (the valid ones are listed).
    """
    from ehagym.spec import parse_overrides

    env_keys = env_kwarg_names(env_id) if env_id is not None else None
    d = parse_overrides(items, {"env": env_keys, "eval": EVAL_KEYS, **{c: None for c in controllers}})
    return d.get("env", {}), {c: d[c] for c in controllers if c in d}, d.get("eval", {})


def parse_value(text: str) -> Any:
    """A ``--set`` value: int, float, then YAML, else the text (:func:`ehagym.spec.parse_value`)."""
    from ehagym.spec import parse_value as parse

    return parse(text)


# ---- evaluate -----------------------------------------------------------------------------------


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per CPU; 1 runs in this process)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="run episodes on local processes or on Ray (default: local)")
    p.add_argument("--ray-address", default=None,
                   help="address of a running Ray cluster (default: start a local Ray instance)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value: env.<kwarg>, <controller>.<key>, eval.transient "
                        "(repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_evaluate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", required=True,
                   help="environment id, e.g. ehagym/EHA-v0 or ehagym/HydraulicArm-v0")
    from ehagym.registry import controller_names, scheme_names

    p.add_argument("--controllers", required=True,
                   help=f"comma-separated controllers: registered names ({', '.join(controller_names())}) "
                        f"and/or SCHEME:PATH with a scheme in {scheme_names()}: residual:PATH (a folder "
                        "made by 'ehagym train'), sb3:[ALGO:]PATH.zip (a stable-baselines3 model), "
                        "config:FILE.yaml (a saved config whose 'controller:' key names the law, e.g. "
                        "config:controllers/tuned/ideal/blf_dsc.yaml, shipped with ehagym)")
    p.add_argument("--episodes", type=int, default=10, help="number of randomized episodes (default 10)")
    p.add_argument("--seed", type=int, default=0,
                   help="first seed; episodes use seed, seed+1, ... (default 0)")
    p.add_argument("--out", required=True, help="output folder (JSON, CSV, Markdown, box plots)")
    p.add_argument("--resume", action="store_true",
                   help="reuse the finished episodes in --out and compute only the rest")
    p.add_argument("--metrics", default=None,
                   help="comma-separated metrics for the Markdown table and box plots (default: all)")
    p.add_argument("--transient", type=float, default=None,
                   help="initial transient excluded from the metrics [s] (default 0.5)")
    p.add_argument("--no-plots", action="store_true", help="skip the box plots")
    _add_common(p)


def _check_common(args: argparse.Namespace) -> None:
    """Refuse bad ``--workers`` and an ``--out`` that is a file (before anything is written)."""
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be >= 1 (or left out: one per CPU), got {args.workers}")
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise CLIError(f"--out {args.out!r} is a file; give a folder")


def _check_env(env_id: str, env_kwargs: dict[str, Any], transient: float, t_end: float | None) -> None:
    """Refuse an env the harness cannot drive and a metric window outside the episode.

    The env must be an ehagym env (or one with its interface: ``n_actuators``); the window
    ``transient <= t < t_end`` must be non-empty and start inside the episode.
    """
    from ehagym.envs.registration import available_envs, make_env

    if not transient >= 0.0:
        raise CLIError(f"--transient must be >= 0 s, got {transient}")
    env = make_env(env_id, env_kwargs)
    try:
        u = env.unwrapped
        if not hasattr(u, "n_actuators"):
            raise CLIError(f"--env {env_id!r} is not an ehagym environment (the controllers drive "
                           f"electrohydraulic actuators); valid ids are {available_envs()}")
        cfg = getattr(u, "config", None)
        length = cfg.termination.episode_length if cfg is not None else getattr(u, "episode_length", None)
    finally:
        env.close()
    end = length if t_end is None else (t_end if length is None else min(t_end, length))
    if end is not None and not transient < end:
        what = f"eval.t_end = {t_end} s" if t_end is not None and end == t_end else \
            f"the episode (env.episode_length = {length} s)"
        raise CLIError(f"--transient {transient} s leaves no metric window: it must be shorter than {what}")


def _run_evaluate(args: argparse.Namespace) -> int:
    specs = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if args.episodes < 1:
        raise CLIError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise CLIError(f"--seed must be >= 0 (episode seeds are non-negative), got {args.seed}")
    _check_common(args)
    from ehagym.evaluation import executors
    from ehagym.evaluation.lock import folder_lock

    if Path(args.out).is_dir():  # a folder another run holds is refused now, before any worker starts
        with folder_lock(args.out, "ehagym evaluate"):
            pass
    # the worker processes start up while this process loads the harness and checks the run
    # (nothing is computed before): the pool is started before the harness is imported
    ex = executors.open_executor(args.workers, args.backend, args.ray_address)
    try:
        if not args.resume and len(specs) * args.episodes >= 4 * ex.workers:
            ex.start(args.env)
        from ehagym.evaluation.metrics import DEFAULT_TRANSIENT, check_metric_names
        from ehagym.evaluation.runner import resolve_controllers

        metrics = check_metric_names([m.strip() for m in args.metrics.split(",")]) if args.metrics else None
        labels = [e.label for e in resolve_controllers(specs)]
        env_kwargs, ctrl_cfg, ev = apply_overrides(args.overrides, labels, args.env)
        default = DEFAULT_TRANSIENT if args.transient is None else args.transient
        transient = float(ev.get("transient", default))
        args.t_end = ev.get("t_end")
        _check_env(args.env, env_kwargs, transient, args.t_end)
        with folder_lock(args.out, "ehagym evaluate"):  # the episodes, the summary and the plots: one run
            return _evaluate_into(args, specs, metrics, env_kwargs, ctrl_cfg, float(transient), ex)
    finally:
        ex.close(terminate=sys.exc_info()[0] is not None)


def _evaluate_into(args: argparse.Namespace, specs: list[str], metrics: list[str] | None,
                   env_kwargs: dict[str, Any], ctrl_cfg: dict[str, dict[str, Any]], transient: float,
                   executor: Any = None) -> int:
    from ehagym.evaluation.runner import commit_run, evaluate, staging_dir

    if not args.no_plots:  # matplotlib loads while the episodes run (this process mostly waits then)
        import threading

        from ehagym.evaluation import plots

        threading.Thread(target=plots._plt, daemon=True).start()
    result = evaluate(
        specs,
        args.env,
        range(args.seed, args.seed + args.episodes),
        env_kwargs=env_kwargs,
        controller_configs=ctrl_cfg,
        transient=transient,
        t_end=args.t_end,
        workers=args.workers,
        backend=args.backend,
        ray_address=args.ray_address,
        out=args.out,
        resume=args.resume,
        progress=not args.no_progress,
        commit=False,
        executor=executor,
    )
    # the summary and plots are staged beside the episodes; the run replaces the results of --out
    # only once all of it is written (a failure here leaves them as they were)
    stage = staging_dir(args.out)
    staged = result.save(stage, metrics)
    if not args.no_plots:
        from ehagym.evaluation.plots import BOX_METRICS, boxplots

        box = [m for m in (metrics or BOX_METRICS) if m != "feasibility_margin"]
        staged["boxplots"] = boxplots(result, stage / "boxplots.png", box)
    commit_run(args.out)
    files = {k: Path(args.out) / p.name for k, p in staged.items()}
    print(result.to_markdown(metrics))
    print(f"episodes: {result.n_computed} computed, {result.n_reused} reused")
    for name, path in files.items():
        print(f"wrote {name}: {path}")
    return 0


# ---- reproduce ----------------------------------------------------------------------------------


def _add_reproduce(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results/reproduce", help="output folder (default results/reproduce)")
    p.add_argument("--settings", default="ideal,encoder8bit",
                   help="comma-separated sensor settings (default ideal,encoder8bit)")
    p.add_argument("--controllers", default=None,
                   help="comma-separated controllers, as for 'ehagym evaluate' (default: the paper's "
                        "comparison, the controllers that declare a place in the reproduction, and in "
                        "a setting its extra ones)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    _add_common(p)


def _run_reproduce(args: argparse.Namespace) -> int:
    from ehagym.evaluation import reproduce as rep

    settings = [s.strip() for s in args.settings.split(",") if s.strip()]
    _check_common(args)
    controllers = None
    if args.controllers is not None:
        from ehagym.registry import parse_spec

        controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
        if not controllers:
            raise CLIError("--controllers names no controller")
        for spec in controllers:
            parse_spec(spec)  # an unknown one is refused here, the registered ones listed
    names = list(rep.default_controllers() if controllers is None else controllers)
    env_kwargs, ctrl_cfg, ev = apply_overrides(args.overrides, names, rep.ENV_ID)
    out = rep.reproduce(
        args.out,
        settings=settings,
        controllers=controllers,
        workers=args.workers,
        backend=args.backend,
        ray_address=args.ray_address,
        env_overrides=env_kwargs,
        controller_configs=ctrl_cfg,
        transient=ev.get("transient"),
        figures=not args.no_figures,
        progress=not args.no_progress,
    )
    print(Path(out["markdown"]).read_text(encoding="utf-8"))
    for name, path in out.items():
        if name != "table":
            print(f"wrote {name}: {path}")
    return 0


# ---- parser -------------------------------------------------------------------------------------


def _tune() -> ModuleType:
    from ehagym.evaluation.tuning import cli as tune

    return tune


def _protocol() -> ModuleType:
    from ehagym.evaluation.tuning import protocol

    return protocol


def _calibration() -> ModuleType:
    from ehagym.evaluation import calibration

    return calibration


def _bench() -> ModuleType:
    from ehagym import bench

    return bench


#: ehagym's own subcommands (those of the entry-point group ``ehagym.commands`` come after them).
COMMANDS: dict[str, Command] = {
    "evaluate": Command("evaluate controllers on randomized episodes", _add_evaluate, _run_evaluate),
    "reproduce": Command("reproduce the paper's Table II and Figs. 5-10 in simulation",
                         _add_reproduce, _run_reproduce),
    "tune": Command.deferred(_tune, "tune a controller on Optuna with the shared objective"),
    "protocol": Command.deferred(
        _protocol, "compare controllers: restarted studies, a selection set, a final test, the ranking rule"),
    "calibrate": Command.deferred(
        _calibration, "fit the bench_real preset on PI's Table II row; predict the tuned laws' rows"),
    "bench": Command.deferred(
        _bench, "speed suite (JSON), gym-electric-motor as the reference in the same run"),
}


def _commands(chosen: str | None) -> dict[str, Command | None]:
    """Every subcommand: ehagym's, then the group's; ``None`` for those whose entry point is not loaded.

    A registered command's entry point is loaded when it is chosen, or when the commands are
    listed (nothing chosen); running one of ehagym's own loads none.
    """
    out: dict[str, Command | None] = dict(COMMANDS)
    for name in registry.command_names():
        if name not in out:
            out[name] = None
            if chosen is None or chosen == name:
                try:
                    out[name] = registry.command(name)
                except ImportError as err:
                    out[name] = Command(f"not available: {err}", _no_arguments, _unavailable(name, err))
    return out


def _no_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rest", nargs=argparse.REMAINDER)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """Build the argument parser: only the subcommand about to run declares its arguments.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments about to be parsed (they decide which subcommand builds its arguments).
    """
    parser = argparse.ArgumentParser(
        prog="ehagym",
        description="Gymnasium environments and a controller-evaluation harness for electrohydraulic "
                    "actuators.",
    )
    from ehagym import __version__

    parser.add_argument("--version", action="version", version=f"ehagym {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    chosen = next((a for a in (argv or []) if not a.startswith("-")), None)
    for name, cmd in _commands(chosen).items():
        help_ = cmd.help if cmd is not None else None
        p = sub.add_parser(name, help=help_, description=help_)
        if cmd is None or chosen != name:
            _no_arguments(p)
            continue
        try:
            cmd.add_arguments(p)
        except ImportError as err:  # a deferred command whose module (or a dependency) is missing
            p.description = f"{cmd.help} -- not available: {err}"
            p.set_defaults(_run=_unavailable(name, err))
            _no_arguments(p)
            continue
        p.set_defaults(_run=cmd.run)
    return parser


def _unavailable(name: str, err: Exception) -> Any:
    def run(args: argparse.Namespace) -> int:
        raise CLIError(f"'ehagym {name}' is not available: {err}")

    return run


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ehagym`` console script.

    Returns
    -------
    int
        Exit status: 0 on success, 2 on a user error (a message on stderr, no traceback).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    # numba's OpenMP workers spin while waiting by default: on a loaded machine each parallel
    # batch call then costs a scheduler time slice. Passive waiting costs nothing on free cores.
    # Set for this command's own process only (before the OpenMP runtime starts); a user's setting wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from ehagym.evaluation.executors import quick_exit

    quick_exit()  # the command's process ends after it: no final garbage collection
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    import errno
    import signal

    from ehagym.evaluation.lock import FolderBusyError

    stopped = {"code": 130}

    def _stop(signum: int, frame: Any) -> None:  # SIGTERM ends the command like Ctrl-C (workers stop)
        stopped["code"] = 128 + signum
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        # the finished work stays (staged episodes, the study's journal) for --resume
        print(f"ehagym {args.command}: stopped; what finished is kept, rerun with --resume", file=sys.stderr)
        return stopped["code"]
    except (ValueError, ImportError, FileNotFoundError, FolderBusyError) as err:
        # user errors: unknown controller / env / metric / key, missing optional dependency, busy folder;
        # one line (a settings error lists its fields on indented lines: they are joined)
        text = "; ".join(line.strip() for line in str(err).splitlines() if line.strip())
        print(f"ehagym {args.command}: error: {text.replace(':; ', ': ')}", file=sys.stderr)
        return 2
    except OSError as err:  # a full disk, a read-only or forbidden folder: nothing was replaced
        if err.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EROFS):
            raise
        where = f" ({err.filename})" if err.filename else ""
        print(f"ehagym {args.command}: error: {err.strerror or err}{where}; the previous results are "
              "as they were", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

