"""A law added as one module, its config, its box and one entry-point line is usable everywhere.

The module below declares a PD law the way ``agents/pi.py`` declares PI (:func:`agents.base.declare`);
its default config and search box lie beside it, and a temporary ``dist-info`` holds its one
entry-point line. Nothing else is edited, and the law appears in the registry, the residual
bases, ``ehagym evaluate``, ``ehagym tune`` and ``ehagym reproduce --controllers``, and as the
base of a residual policy.
"""

from __future__ import annotations

import json
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

from ehagym import registry
from ehagym.cli import main

LAW = textwrap.dedent('''
    """PD on the measured tracking error: ``u = k_p e + k_d (yd_1 - ydot)`` [V] (SI)."""
    from pathlib import Path
    from typing import Annotated

    import numpy as np
    from pydantic import Field
    from pydantic.dataclasses import dataclass

    from agents.base import CONFIG_CFG, Y_D, YD1, YDOT, ActuatorController, Y, declare
    from agents.kernels import NF, begin_row, measurements, njit, normalized


    @dataclass(config=CONFIG_CFG)
    class PDConfig:
        k_p: Annotated[float, Field(ge=0.0, le=1e6)] = 150.0
        k_d: Annotated[float, Field(ge=0.0, le=1e4)] = 1.0


    @njit
    def _pd_law(m, p, s, sg):
        e = m[Y_D] - m[Y]
        u = p[0] * e + p[1] * (m[YD1] - m[YDOT])
        s[0] = u
        sg[0] = -e
        sg[1] = u
        return u


    @njit
    def pd_kernel(obs, envs, starts, P, S, S0, out, sig):
        m = np.empty(NF)
        for r in range(envs.shape[0]):
            i = begin_row(envs, starts, S, S0, r)
            for j in range(P.shape[1]):
                u = _pd_law(measurements(obs, r, j, m), P[i, j], S[i, j], sig[r, j])
                out[r, j] = normalized(u, P[i, j, 2])


    class PDController(ActuatorController):
        signals = ("z1", "u")
        kernel = pd_kernel

        def constants(self):
            return np.array([self.config.k_p, self.config.k_d, self.params.u_max])

        def initial_state(self):
            return np.zeros(1)


    HERE = Path(__file__).parent
    pd = declare("pd", PDController, PDConfig, HERE / "pd.yaml", "PD on the measured error (test law)",
                 box=HERE / "pd_box.yaml")
''')
CONFIG = "k_p: 200.0\nk_d: 2.0\n"
BOX = textwrap.dedent('''
    controller: pd
    params:
      k_p: {low: 10.0, high: 1.0e+4, log: true}   # [V/m]
      k_d: {low: 0.1, high: 100.0, log: true}     # [V s/m]
    structural_edges: {}
''')
ARM = "ehagym/HydraulicArm-v0"


@pytest.fixture(scope="module")
def pd_law(tmp_path_factory):
    """The law's module, config and box, and its one entry-point line, on ``sys.path``."""
    pkg = tmp_path_factory.mktemp("lawpkg")
    (pkg / "declared_pd.py").write_text(LAW)
    (pkg / "pd.yaml").write_text(CONFIG)
    (pkg / "pd_box.yaml").write_text(BOX)
    dist = pkg / "declared_pd-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: declared_pd\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[ehagym.controllers]\npd = declared_pd:pd\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(pkg))
        yield pkg
    # the module leaves with its path (tests/test_example_law.py registers another law named pd)
    sys.modules.pop("declared_pd", None)


def test_the_law_is_registered_and_derived_everywhere(pd_law):
    from agents import base
    from agents.residual import vec

    assert "pd" in registry.controller_names() and "pd" in base.REGISTRY and "pd" in base.CONTROLLERS
    assert "pd" in registry.laws() and "pd" in vec.BASES  # it declares a box: a law, a usual base
    law = base.REGISTRY["pd"]
    assert law.name == "pd" and law.config_path == pd_law / "pd.yaml"
    env = gym.make(ARM)
    env.reset(seed=0)
    ctrl = registry.make_controller("pd", env)
    assert [a.config.k_p for a in ctrl.actuators] == [200.0, 200.0]  # its default config file
    assert registry.fingerprint("pd") != registry.fingerprint("pd", {"k_p": 100.0})


def test_the_law_is_evaluated_tuned_and_reproduced_by_the_cli(pd_law, tmp_path, capsys):
    common = ["--workers", "1", "--no-progress"]
    assert main(["evaluate", "--env", ARM, "--controllers", "pi,pd", "--episodes", "1", "--out",
                 str(tmp_path / "ev"), "--no-plots", "--set", "env.episode_length=0.3",
                 "--transient", "0.1", *common]) == 0
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert "pd" in json.dumps(summary)
    tune = ["tune", "--controller", "pd", "--setting", "ideal", "--trials", "2",
            "--out", str(tmp_path / "tu"), *common]
    for key, v in (("episode_length", 0.4), ("transient", 0.1), ("n_random", 1), ("corners", "false"),
                   ("rescore_plants", 2), ("rescore_length", 0.4), ("top_k", 2), ("n_startup", 2),
                   ("batch", 2)):
        tune += ["--set", f"tune.{key}={v}"]
    assert main(tune) == 0  # its declared box, no --box
    rec = json.loads((tmp_path / "tu" / "pd.study.json").read_text())
    assert rec["box"]["params"].keys() == {"k_p", "k_d"}
    assert main(["reproduce", "--controllers", "pi,pd", "--settings", "ideal", "--out", str(tmp_path / "re"),
                 "--no-figures", "--set", "env.episode_length=0.3", "--set", "eval.transient=0.1",
                 *common]) == 0
    doc = json.loads((tmp_path / "re" / "table2.json").read_text())
    assert list(doc["setting"]["ideal"]) == ["pi", "pd"]
    assert doc["configs"]["ideal"]["pd"] == f"{pd_law.name}/pd.yaml"  # its default config
    capsys.readouterr()


def test_the_law_is_a_residual_base(pd_law):
    from agents.base import make_controller
    from agents.residual.wrapper import ResidualSettings, ResidualWrapper

    assert ResidualSettings(base="pd").base == "pd"
    env = ResidualWrapper(gym.make(ARM, episode_length=0.1), base="pd")
    ref_env = gym.make(ARM, episode_length=0.1)
    env.reset(seed=3)
    obs, _ = ref_env.reset(seed=3)
    ref = make_controller("pd", ref_env)
    for _ in range(5):  # zero residual: the wrapper applies the PD law's own commands
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        for u_base in np.asarray(info["u_base"]).reshape(-1, 2):
            u, _ = ref.predict(obs)
            np.testing.assert_array_equal(u_base, u)
            obs, *_ = ref_env.step(u)
        assert np.array_equal(info["u_applied"], info["u_base"])
