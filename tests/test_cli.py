"""Tests of the ``ehagym`` command line: help, outputs, overrides, bad input, resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import standin  # noqa: F401  (registers standin:ToyEHA-v0)

from ehagym.cli import apply_overrides, main

TOY = "standin:ToyEHA-v0"
TESTS_DIR = str(Path(__file__).resolve().parent)
FAST = ["--set", "env.episode_length=0.3", "--set", "eval.transient=0.05", "--workers", "1", "--no-progress"]


def test_help(capsys):
    for argv in (["--help"], ["evaluate", "--help"], ["reproduce", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "evaluate" in out and "reproduce" in out and "--controllers" in out and "--resume" in out


def test_evaluate_writes_outputs(tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main(["evaluate", "--env", TOY, "--controllers", "pi", "--episodes", "3", "--out", str(out), *FAST])
    assert rc == 0
    for name in ("summary.json", "summary.csv", "episodes.csv", "summary.md", "boxplots.png", "run.json"):
        assert (out / name).stat().st_size > 0, name
    data = json.loads((out / "summary.json").read_text())
    assert data["seeds"] == [0, 1, 2] and data["env_kwargs"] == {"episode_length": 0.3}
    assert "episodes: 3 computed, 0 reused" in capsys.readouterr().out


def _e_max(out: Path) -> float:
    data = json.loads((out / "summary.json").read_text())
    return data["summaries"]["pi"]["feasible"]["actuators"][0]["e_max"]["mean"]


def test_set_overrides_change_the_result(tmp_path):
    args = ["evaluate", "--env", TOY, "--controllers", "pi", "--episodes", "2", "--no-plots", *FAST]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--set", "pi.k_p=400"]) == 0
    assert main([*args, "--out", str(tmp_path / "c"), "--set", "env.gain_spread=0.0"]) == 0
    assert main([*args, "--out", str(tmp_path / "d"), "--set", "eval.transient=0.2"]) == 0
    a = _e_max(tmp_path / "a")
    assert _e_max(tmp_path / "b") < a
    assert _e_max(tmp_path / "c") != a
    assert _e_max(tmp_path / "d") != a
    cfg = json.loads((tmp_path / "b" / "summary.json").read_text())["controller_configs"]
    assert cfg == {"pi": {"k_p": 400}}


def test_apply_overrides_parsing():
    env, ctrl, ev = apply_overrides(
        ["env.sensors=encoder8bit", "env.randomization.payload=2.5", "qlf_dob.k1=1e3", "eval.t_end=2"],
        ["qlf_dob"])
    assert env == {"sensors": "encoder8bit", "randomization": {"payload": 2.5}}
    assert ctrl == {"qlf_dob": {"k1": 1000.0}} and ev == {"t_end": 2}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--controllers", "pi,nope"], "registered controllers are"),
        (["--env", "ehagym/Nope-v0"], "valid ids are"),
        (["--metrics", "e_max,nope"], "valid metrics are"),
        (["--set", "env.nope=1", "--env", "ehagym/EHA-v0"],
         "unknown key 'nope' in --set section 'env'; valid keys are ['backend'"),
        (["--set", "pi.nope=1"], "valid keys are"),
        (["--set", "nope.k=1"], "valid sections are"),
        (["--set", "eval.nope=1"],
         "unknown key 'nope' in --set section 'eval'; valid keys are ['t_end', 'transient']"),
        (["--set", "novalue"], "key=value"),
    ],
)
def test_bad_input_is_a_clear_error(tmp_path, capsys, extra, message):
    argv = ["evaluate", "--env", TOY, "--controllers", "pi", "--episodes", "1", "--out", str(tmp_path), *FAST]
    for flag in ("--controllers", "--env"):
        if flag in extra:
            i = argv.index(flag)
            del argv[i:i + 2]
    rc = main(argv + extra)
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and "Traceback" not in err


def test_every_subcommand_builds_its_arguments():
    from ehagym import cli, registry

    names = [*cli.COMMANDS, *registry.command_names()]
    assert "train" in registry.command_names() and "train" not in cli.COMMANDS  # agents provides it
    for name in names:
        sub = next(a for a in cli.build_parser([name])._actions if a.dest == "command")
        assert callable(sub.choices[name].get_default("_run")), name
        assert "rest" not in {a.dest for a in sub.choices[name]._actions}, name  # its own arguments


def test_a_command_whose_module_is_missing_is_a_clear_error(capsys, monkeypatch):
    # a deferred subcommand whose module cannot be imported is a clear error, not a crash
    from ehagym import cli
    from ehagym.registry import Command

    def missing():
        raise ImportError("No module named 'ehagym._no_such_module'")

    monkeypatch.setitem(cli.COMMANDS, "selftest-missing", Command.deferred(missing, "placeholder"))
    assert main(["selftest-missing"]) == 2
    err = capsys.readouterr().err
    assert "'ehagym selftest-missing' is not available" in err and "_no_such_module" in err


def test_running_an_own_command_loads_no_registered_one(monkeypatch):
    from ehagym import cli, registry

    def refuse(name):
        raise AssertionError(f"entry point {name!r} loaded")

    monkeypatch.setattr(registry, "command", refuse)
    cli.build_parser(["evaluate"])
    with pytest.raises(AssertionError, match="'train'"):
        cli.build_parser(["--help"])  # listing the commands shows their help


def _spawn(out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([TESTS_DIR, env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-m", "ehagym.cli", "evaluate", "--env", TOY, "--controllers", "pi",
           "--episodes", "12", "--out", str(out), "--no-plots", "--no-progress", "--workers", "1",
           "--set", "env.episode_length=0.3", "--set", "env.step_delay=0.004", "--set", "eval.transient=0.05",
           *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def test_resume_after_sigkill(tmp_path):
    out = tmp_path / "killed"
    ep_dir = out / ".staging" / "episodes" / "pi"  # a run's episodes are staged until it finishes
    proc = _spawn(out)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if ep_dir.exists() and len(list(ep_dir.glob("seed_*.json"))) >= 3:
            break
        if proc.poll() is not None:
            pytest.fail(f"run ended before it could be killed: {proc.communicate()}")
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    finished = sorted(ep_dir.glob("seed_*.json"))
    assert 3 <= len(finished) < 12, "killed mid-run"
    for f in finished:
        json.loads(f.read_text())  # every file written is complete (atomic replace)
    stamps = {f.name: f.stat().st_mtime_ns for f in finished}

    proc = _spawn(out, "--resume")
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    n_done = len(finished)
    assert f"episodes: {12 - n_done} computed, {n_done} reused" in stdout
    committed = out / "episodes" / "pi"
    assert {f.name: (committed / f.name).stat().st_mtime_ns for f in finished} == stamps, \
        "finished episodes not recomputed"
    assert not (out / ".staging").exists()
    data = json.loads((out / "summary.json").read_text())
    assert len(data["episodes"]) == 12 and data["n_reused"] == n_done


def test_import_does_not_pull_torch_or_sb3():
    code = ("import sys, ehagym.cli, ehagym.evaluation, ehagym.evaluation.reproduce, "
            "ehagym.evaluation.plots; "
            "print(sorted(m for m in ('torch', 'stable_baselines3', 'ray') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
