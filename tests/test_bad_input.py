"""Every bad input is a one-line error naming the file, field or allowed range, before any output is touched.

Complex and object actions are refused by the envs' ``step`` (``tests/test_envs.py``). Each case
runs through the command line (``ehagym.cli.main``) with ``--out`` at a folder that
holds the results of an earlier run; the error must name the problem, carry no traceback, and
leave every file of that folder as it was.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from _extras import needs_extra
from _folder import digest

import ehagym  # noqa: F401
from ehagym.cli import main

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "residual_pi_sac"
EHA, ARM = "ehagym/EHA-v0", "ehagym/HydraulicArm-v0"
FAST = ["--episodes", "1", "--workers", "1", "--no-plots", "--no-progress"]
SHORT = ["--set", "env.episode_length=0.1", "--transient", "0.02"]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An existing results folder, and the bad files the cases point at."""
    root = tmp_path_factory.mktemp("bad_input")
    res = root / "results"
    assert main(["evaluate", "--env", EHA, "--controllers", "pi", *FAST, *SHORT, "--out", str(res)]) == 0
    bad = root / "bad.yaml"
    bad.write_text("controller: pi\nk_p: [1, 2\n", encoding="utf-8")
    (root / "a_file").write_text("not a folder", encoding="utf-8")
    cut = root / "truncated_model"
    shutil.copytree(MODEL, cut)
    data = (cut / "model.zip").read_bytes()
    (cut / "model.zip").write_bytes(data[: len(data) // 2])
    garbage = root / "garbage_stats"
    shutil.copytree(MODEL, garbage)
    (garbage / "vecnormalize.pkl").write_bytes(b"not a pickle")
    return {"results": res, "bad_yaml": bad, "a_file": root / "a_file", "truncated": cut, "garbage": garbage}


def evaluate(*args: str, env: str = EHA, controllers: str = "pi") -> list[str]:
    return ["evaluate", "--env", env, "--controllers", controllers, *FAST, *args]


TUNE = ["tune", "--controller", "pi", "--setting", "ideal", "--trials", "1", "--no-progress"]


def case(name: str, argv: list[str], names: list[str], rl: bool = False) -> object:
    """A table row: ``argv`` (``{placeholders}`` from the ``files`` fixture) and what its message names."""
    return pytest.param(argv, names, id=name, marks=[needs_extra("rl")] if rl else [])


CASES = [
    case("config-yaml", evaluate(controllers="config:{bad_yaml}"), ["bad.yaml", "not valid YAML"]),
    case("train-config-yaml", ["train", "--config", "{bad_yaml}"], ["bad.yaml", "not valid YAML"]),
    case("tune-box-yaml", [*TUNE, "--box", "{bad_yaml}"], ["bad.yaml", "not valid YAML"]),
    case("residual-truncated-zip", evaluate(*SHORT, env=ARM, controllers="residual:{truncated}"),
         ["model.zip", "not a readable SAC model"], rl=True),
    case("sb3-truncated-zip", evaluate(*SHORT, env=ARM, controllers="sb3:{truncated}/model.zip"),
         ["model.zip", "not a readable SB3 model"], rl=True),
    case("garbage-vecnormalize", evaluate(*SHORT, env=ARM, controllers="residual:{garbage}"),
         ["garbage_stats/vecnormalize.pkl", "not readable VecNormalize statistics"], rl=True),
    case("sb3-unknown-algorithm", evaluate(*SHORT, env=ARM, controllers="sb3:bogus:{truncated}/model.zip"),
         ["unknown SB3 algorithm 'bogus'", "'SAC'"]),
    case("seed-negative", evaluate(*SHORT, "--seed", "-1"), ["--seed must be >= 0", "-1"]),
    case("env-not-ehagym", evaluate(env="CartPole-v1"), ["'CartPole-v1' is not an ehagym environment", EHA]),
    case("out-is-a-file", evaluate(*SHORT, "--out", "{a_file}"), ["a_file", "is a file"]),
    case("episode-shorter-than-transient", evaluate("--set", "env.episode_length=0.3"),
         ["--transient 0.5 s", "env.episode_length = 0.3 s"]),
    case("transient-longer-than-episode", evaluate("--set", "env.episode_length=0.1", "--transient", "100"),
         ["--transient 100.0 s", "env.episode_length = 0.1 s"]),
    case("transient-negative", evaluate(*SHORT[:2], "--transient", "-1"), ["--transient must be >= 0"]),
    case("workers-zero", evaluate(*SHORT, "--workers", "0"), ["--workers must be >= 1", "got 0"]),
    case("workers-negative", evaluate(*SHORT, "--workers", "-2"), ["--workers must be >= 1", "got -2"]),
    case("randomization-outside-valid-range",
         evaluate("--set", "env.randomize=true", "--set", "env.randomization={{m_payload: [900.0, 1100.0]}}",
                  env=ARM), ["m_payload", "(900.0, 1100.0)", "[0.0, 1000.0]"]),
    case("tune-seed-negative", [*TUNE, "--seed", "-1"], ["--seed must be >= 0"]),
    case("tune-resume-without-study", [*TUNE, "--resume"], ["no study to continue", "pi.journal"]),
    case("train-resume-nonexistent", ["train", "--resume", "{a_file}.zip"], ["a_file.zip", "does not exist"],
         rl=True),
]


@pytest.mark.parametrize(("argv", "names"), CASES)
def test_bad_input_is_a_one_line_error_and_leaves_the_results_alone(files, capsys, argv, names):
    argv = [a.format(**files) for a in argv]
    if argv[0] in ("evaluate", "tune") and "--out" not in argv:
        argv += ["--out", str(files["results"])]
    before = digest(files["results"])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ehagym {argv[0]}: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for name in names:
        assert name.format(**files) in err, (name, err)
    assert digest(files["results"]) == before


BLOCK_RL = "import sys; sys.modules['torch'] = None; sys.modules['stable_baselines3'] = None; "


@pytest.mark.parametrize("argv", [
    ["train", "--set", "train.total_timesteps=10"],
    evaluate(*SHORT, env=ARM, controllers=f"residual:{MODEL}"),
], ids=["train", "residual"])
def test_without_the_rl_extra_the_extra_is_named(files, argv):
    if argv[0] == "evaluate":
        argv = [*argv, "--out", str(files["results"])]
    before = digest(files["results"])
    code = BLOCK_RL + "from ehagym.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "optional extra 'rl'" in proc.stderr and "pip install 'ehagym[rl]'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert digest(files["results"]) == before


def test_randomization_ranges_are_checked_against_the_valid_range_at_construction():
    from ehagym.scenario.randomization import RandomizationConfig

    with pytest.raises(ValueError, match=r"m_payload: range \(900.0, 1100.0\) .*\[0.0, 1000.0\]"):
        RandomizationConfig(m_payload=(900.0, 1100.0))
    with pytest.raises(ValueError, match=r"p_s: range .* \(0.0, 100000000.0\]"):
        RandomizationConfig(p_s=(0.0, 40e5))
    RandomizationConfig(m_payload=(0.0, 1000.0))  # the edges of the valid range are valid
