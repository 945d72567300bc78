"""A third party's parametric law, registered by entry point, is tuned and evaluated like the paper's laws."""

from __future__ import annotations

import textwrap

import pytest

from ehagym import registry
from ehagym.evaluation.runner import evaluate
from ehagym.evaluation.tuning.box import config_from_params, load_box
from ehagym.evaluation.tuning.cli import run_study
from ehagym.evaluation.tuning.objective import TuneSettings
from ehagym.evaluation.tuning.study import study_trials

LAW = textwrap.dedent('''
    """A PD law on the measured tracking error (a third party's law with gains)."""
    import numpy as np

    from ehagym.envs import layout
    from ehagym.registry import ControllerFactory


    class PDLaw:
        def __init__(self, env, config=None):
            cfg = {"k_p": 200.0, "k_d": 2.0, **(config or {})}
            self.config = cfg
            self.n = env.unwrapped.n_actuators
            self.u_max = np.array([p.u_max for p in env.unwrapped.nominal_actuator_params])

        def reset(self):
            pass

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            v = layout.decode(obs, self.n)  # SI: e [m], ydot and the reference rate [m/s]
            u = -self.config["k_p"] * v["e"] - self.config["k_d"] * (v["ydot"] - v["yd_1"])
            return np.clip(u / self.u_max, -1.0, 1.0).astype(np.float32), state


    pd = ControllerFactory(PDLaw, doc="PD on the measured error (example)")
''')
BOX = textwrap.dedent('''
    controller: pd
    params:
      k_p: {low: 10.0, high: 1.0e+4, log: true}   # [V/m]
      k_d: {low: 0.1, high: 100.0, log: true}     # [V s/m]
    structural_edges: {}
''')


@pytest.fixture()
def pd_law(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "pdlaw.py").write_text(LAW)
    dist = pkg / "pdlaw-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: pdlaw\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[ehagym.controllers]\npd = pdlaw:pd\n")
    monkeypatch.syspath_prepend(str(pkg))
    box = tmp_path / "pd_box.yaml"
    box.write_text(BOX)
    assert "pd" in registry.controller_names()
    return box


def test_a_registered_law_is_tuned_and_evaluated_beside_pi(pd_law, tmp_path):
    st = TuneSettings(episode_length=0.6, transient=0.1, n_random=1, corners=False, rescore_plants=2,
                      rescore_length=0.6, top_k=2, n_startup=2, batch=2)
    rec = run_study("pd", "ideal", 2, 0, tmp_path / "study", settings=st, progress=False,
                    box_path=pd_law)
    assert rec["box"]["params"].keys() == {"k_p", "k_d"}
    assert rec["rescore"][0]["params"].keys() == {"k_p", "k_d"}
    trials = study_trials(tmp_path / "study", "pd", "ideal")
    assert trials[0][0] == {"k_p": 200.0, "k_d": 2.0}  # the warm start is the law's default config
    assert "limits" in rec and rec["limits"]["enabled"]
    res = evaluate(["pi", "pd"], "ehagym/HydraulicArm-v0", [3, 4],
                   env_kwargs={"episode_length": 0.6, "randomize": "paper_bounds"}, transient=0.1, workers=1,
                   controller_configs={"pd": config_from_params("pd", rec["best_params"])})
    assert {e.controller for e in res.episodes} == {"pi", "pd"}
    assert all(e.status == "ok" for e in res.episodes)


def test_a_law_without_a_box_is_a_clear_error(pd_law):
    with pytest.raises(ValueError, match="no search box for controller 'pd'"):
        load_box("pd")
