"""The controller registry: entry points, schemes, clear errors, third-party controllers."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents.base import REGISTRY
from ehagym import registry
from ehagym.evaluation.runner import evaluate


def test_entry_points_are_agents_registry():
    # every law agents knows is registered, and nothing else is (pyproject.toml declares them)
    assert registry.controller_names() == sorted(REGISTRY)
    assert all(law.name == name for name, law in REGISTRY.items())  # the entry point names its declaration
    assert registry.scheme_names() == ["config", "residual", "sb3"]


def test_the_lists_of_controllers_are_read_from_the_declarations():
    from agents.residual.vec import BASES
    from ehagym.evaluation import reproduce as R

    assert registry.laws() == ["blf_dsc", "pi", "qlf_dob"]  # the names that declare a box
    assert BASES == (None, "blf_dsc", "pi", "qlf_dob")
    assert R.CONTROLLERS == ("pi", "pi_tuned", "qlf_dob", "qlf_dob_matched", "blf_dsc", "blf_dsc_paper")
    assert R.SETTING_EXTRA_CONTROLLERS == {"encoder8bit": ("blf_dsc_bench",)}
    assert R.TUNED_STUDIES == {"pi_tuned": "pi", "qlf_dob": "qlf_dob", "blf_dsc": "blf_dsc"}
    assert R.PAPER_COLUMN == {"pi": "PI", "pi_tuned": "PI", "qlf_dob": "QLFDOB", "qlf_dob_matched": "QLFDOB",
                              "blf_dsc": "Proposed", "blf_dsc_paper": "Proposed", "blf_dsc_bench": "Proposed"}


def test_unknown_spec_lists_names_and_schemes():
    with pytest.raises(registry.UnknownControllerError, match=r"'pid'.*'pi'.*'residual', 'sb3'"):
        registry.make_controller("pid", gym.make("ehagym/EHA-v0"))
    with pytest.raises(ValueError, match="nope:x"):
        registry.parse_spec("nope:x")
    assert registry.parse_spec("residual:models/a:b") == ("residual", "models/a:b")


def test_ehagym_never_imports_agents():
    code = ("import sys, gymnasium as gym, ehagym, ehagym.evaluation, ehagym.cli, ehagym.registry as r; "
            "r.controller_names(); gym.make('ehagym/HydraulicArm-v0'); "
            "ehagym.cli.build_parser(['evaluate']); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'agents'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_third_party_controller_by_entry_point(tmp_path, monkeypatch):
    # the documented example: a package declaring a factory under "ehagym.controllers"
    (tmp_path / "bangpkg").mkdir()
    (tmp_path / "bangpkg" / "__init__.py").write_text(textwrap.dedent('''
        import numpy as np
        from ehagym.registry import ControllerFactory

        class BangBang:
            def __init__(self, env, config=None):
                self.gain = float((config or {}).get("gain", 1.0))
            def reset(self):
                pass
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                return np.clip(-self.gain * np.sign(obs[..., 10::12]), -1, 1).astype(np.float32), state

        bang = ControllerFactory(BangBang, doc="bang-bang on the measured error")
        '''))
    dist = tmp_path / "bangpkg-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: bangpkg\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[ehagym.controllers]\nbang = bangpkg:bang\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "bang" in registry.controller_names()
    res = evaluate(["pi", "bang"], "ehagym/EHA-v0", [0], env_kwargs={"episode_length": 0.05},
                   transient=0.01, workers=1, controller_configs={"bang": {"gain": 0.5}})
    assert [e.status for e in res.episodes] == ["ok", "ok"]
    assert registry.fingerprint("bang", {"gain": 0.5}) != registry.fingerprint("bang", {"gain": 1.0})


def test_an_entry_point_of_the_wrong_type_is_named(tmp_path, monkeypatch):
    (tmp_path / "badpkg.py").write_text("def make(env, config=None):\n    return None\n")
    dist = tmp_path / "badpkg-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: badpkg\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[ehagym.controllers]\nbad = badpkg:make\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(TypeError, match="'bad'.*not a ehagym.registry.ControllerFactory"):
        registry.make_controller("bad", gym.make("ehagym/EHA-v0"))


def test_named_controller_by_registry_equals_agents():
    from agents.base import make_controller

    env = gym.make("ehagym/HydraulicArm-v0")
    obs, _ = env.reset(seed=3)
    for name in ("pi", "qlf_dob", "blf_dsc"):
        a = registry.make_controller(name, env).predict(obs)[0]
        b = make_controller(name, env).predict(obs)[0]
        assert np.array_equal(a, b)
    assert Path(registry.__file__).parent.name == "ehagym"


def test_config_scheme_runs_a_saved_config(tmp_path, monkeypatch):
    # config:FILE builds the law its 'controller:' key names with the file's values, exactly as
    # make_controller(name, env, config=FILE); shipped files resolve from any folder
    from agents.base import CONFIG_DIR
    from ehagym.evaluation.episode import run_controller

    monkeypatch.chdir(tmp_path)
    spec = "config:controllers/tuned/ideal/blf_dsc.yaml"
    env_id = "ehagym/HydraulicArm-v0"
    runs = [run_controller(env_id, spec, seed=4, max_steps=30),
            run_controller(env_id, "blf_dsc", seed=4, max_steps=30,
                           config=_yaml(CONFIG_DIR / "tuned/ideal/blf_dsc.yaml")),
            run_controller(env_id, "blf_dsc", seed=4, max_steps=30)]
    u = [r.trace.u for r in runs]
    assert np.array_equal(u[0], u[1])
    assert not np.array_equal(u[0], u[2])  # the tuned values are not the default's
    assert runs[0].result.controller == spec
    env = gym.make(env_id)
    assert registry.make_controller(spec, env).name == spec
    own = tmp_path / "mine.yaml"
    own.write_text("controller: pi\nk_p: 50.0\n")
    fp = registry.fingerprint(f"config:{own}")
    assert registry.make_controller(f"config:{own}", env).name == f"config:{own}"
    own.write_text("controller: pi\nk_p: 60.0\n")
    assert registry.fingerprint(f"config:{own}") != fp
    (tmp_path / "bad.yaml").write_text("k_p: 50.0\n")
    with pytest.raises(ValueError, match="'controller' must name a registered controller"):
        registry.make_controller(f"config:{tmp_path / 'bad.yaml'}", env)
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        registry.make_controller("config:nope.yaml", env)


def _yaml(path):
    """The mapping of a YAML file."""
    import yaml

    return yaml.safe_load(Path(str(path)).read_text(encoding="utf-8"))
