"""The wheel holds everything the code loads, and a non-editable install runs from any folder.

The wheel is built from this checkout and installed with ``pip install --no-deps --target`` into a
temporary folder that goes first on ``PYTHONPATH``; the dependencies come from the test's own
environment. From an empty working directory the installed package then builds every registered
controller, runs ``python -m ehagym`` and a short evaluation, and an audit hook checks that not one
file of the checkout is opened: what the code reads at run time comes from the wheel.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_CHECK = r"""
import json, os, sys
root, prefix = sys.argv[1] + os.sep, sys.prefix + os.sep  # the checkout, and its venv (dependencies)
opened = []
def hook(event, args):
    if event == "open" and isinstance(args[0], str):
        path = os.path.abspath(args[0])
        if path.startswith(root) and not path.startswith(prefix):
            opened.append(path)
sys.addaudithook(hook)
import gymnasium as gym
import ehagym, ehagym.configs, agents
from ehagym import registry
from ehagym.cli import main
built = {}
for env_id in ehagym.ENV_IDS:
    env = gym.make(env_id, episode_length=0.02)
    for name in registry.controller_names():
        ctrl = registry.make_controller(name, env)
        obs, _ = env.reset(seed=0)
        built[f"{env_id}:{name}"] = ctrl.predict(obs)[0].shape[0]
from agents.residual.config import CONFIG_DIR, load_config
for p in sorted(CONFIG_DIR.iterdir()):
    if p.name.endswith(".yaml"):
        load_config(p)
bench = []  # residual.base_config names a shipped file: it resolves from the installed package
for p in sorted((CONFIG_DIR / "bench").iterdir()):
    if p.name.endswith(".yaml"):
        bench.append(sorted(load_config(p).residual.base_config_mapping()))
rc = main(["evaluate", "--env", "ehagym/EHA-v0", "--controllers", "pi,blf_dsc", "--episodes", "1",
           "--out", "r", "--workers", "1", "--no-plots", "--no-progress", "--set", "env.episode_length=0.05",
           "--transient", "0.01"])
print(json.dumps({"rc": rc, "built": built, "opened": opened, "configs": str(ehagym.configs.ROOT),
                  "bench": bench,
                  "agents": agents.__file__}))
"""


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # build from a fresh copy of the sources: a stale build/ folder of the checkout cannot leak in
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel")
    junk = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("ehagym", "agents", "configs"):
        shutil.copytree(ROOT / name, src / name, ignore=junk)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(out), str(src)], check=True, capture_output=True, cwd=out)
    (whl,) = out.glob("ehagym-*.whl")
    return whl


def test_wheel_holds_every_shipped_config(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in (ROOT / "configs").rglob("*"):
        if f.is_file() and "__pycache__" not in f.parts:
            assert f"ehagym/configs/{f.relative_to(ROOT / 'configs').as_posix()}" in names, f
    eps = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "[ehagym.controllers]" in eps and "[ehagym.controller_schemes]" in eps


def test_installed_wheel_runs_from_an_empty_folder(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site),
                    str(wheel)], check=True, capture_output=True)
    work = tmp_path / "empty"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    res = subprocess.run([sys.executable, "-c", _CHECK, str(ROOT)], cwd=work, env=env, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["rc"] == 0
    assert got["opened"] == [], "the installed package read files of the checkout"
    assert got["configs"].startswith(str(site)) and got["agents"].startswith(str(site))
    assert {k.split(":")[-1] for k in got["built"]} >= {"pi", "qlf_dob", "blf_dsc"}
    assert len(got["bench"]) == 4 and all("k_p" in b or "k1" in b for b in got["bench"])
    assert (work / "r" / "summary.json").is_file()
    helped = subprocess.run([sys.executable, "-m", "ehagym", "--help"], cwd=work, env=env,
                            capture_output=True, text=True, timeout=120)
    assert helped.returncode == 0 and "reproduce" in helped.stdout and "bench" in helped.stdout
    # the speed suite is a real subcommand of the installed package (its module ships in the wheel)
    helped = subprocess.run([sys.executable, "-m", "ehagym", "bench", "--help"], cwd=work, env=env,
                            capture_output=True, text=True, timeout=120)
    assert helped.returncode == 0 and "--readme" in helped.stdout, helped.stderr[-2000:]
