"""``ehagym tune``: reproducible seeded studies, resume after ``kill -9``, seeds, edges, the CLI.

Tiny budgets: 0.6-s episodes on the nominal plant and one random ``paper_bounds`` plant.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna  # noqa: E402, F401
import pytest

from ehagym.cli import main  # noqa: E402
from ehagym.evaluation.metrics import ActuatorMetrics  # noqa: E402
from ehagym.evaluation.runner import EpisodeResult  # noqa: E402
from ehagym.evaluation.seeds import check_unregistered  # noqa: E402
from ehagym.evaluation.tuning.box import config_from_params, default_params, edge_hits, edge_verdict, load_box
from ehagym.evaluation.tuning.cli import run_study
from ehagym.evaluation.tuning.objective import TuneSettings, plant_costs, score
from ehagym.evaluation.tuning.plants import heldout_plants, training_plants
from ehagym.evaluation.tuning.study import ask_slot, journal_storage, open_study, study_meta, study_trials
from ehagym.physics.coupled import load_arm_plant_params, reflected_masses

SMALL = {"episode_length": 0.6, "transient": 0.1, "n_random": 1, "corners": False, "rescore_plants": 1,
         "rescore_length": 0.6, "top_k": 2, "n_startup": 2, "batch": 2}
SMALL_SET = [f"tune.{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in SMALL.items()]
SETTINGS = TuneSettings(**SMALL)
ROOT = Path(__file__).resolve().parents[1]


def _study(out: Path, n: int, *, workers: int = 1, seed: int = 0, resume: bool = False) -> dict:
    return run_study("pi", "ideal", n, seed, out, workers=workers, resume=resume, settings=SETTINGS,
                     progress=False)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[dict, float]]:
    """An uninterrupted seeded 4-trial study in this process."""
    out = tmp_path_factory.mktemp("ref")
    _study(out, 4)
    return study_trials(out, "pi", "ideal")


def test_seeded_study_with_two_workers_gives_the_same_trials_twice(tmp_path, reference):
    _study(tmp_path / "a", 4, workers=2)
    _study(tmp_path / "b", 4, workers=2)
    a = study_trials(tmp_path / "a", "pi", "ideal")
    b = study_trials(tmp_path / "b", "pi", "ideal")
    assert sorted(a) == [0, 1, 2, 3]
    assert a == b
    assert a == reference  # the workers do not change the study, only the batch does
    # the comparison can fail: another seed gives other trials
    _study(tmp_path / "c", 4, workers=1, seed=1)
    assert study_trials(tmp_path / "c", "pi", "ideal") != a


@pytest.mark.parametrize("asked", [1, 2])
def test_resume_re_asks_stale_trials_with_their_parameters(tmp_path, reference, asked):
    """A kill while batch 1 was asked (``asked`` of its 2 slots) and evaluated, before any tell."""
    _study(tmp_path, 2)  # slots 0, 1 complete
    meta = study_meta("pi", "ideal", 0, SETTINGS, load_box("pi"), {})
    meta["batch"] = 2
    study = open_study(tmp_path / "pi.journal", "pi-ideal", meta, resume=True)
    dists = load_box("pi").distributions()
    for j in range(2, 2 + asked):  # asked exactly as run_study asks them, then left RUNNING
        ask_slot(study, j, 0, SETTINGS, dists)
    rec = _study(tmp_path, 4, resume=True)
    trials = optuna.load_study(study_name="pi-ideal", storage=journal_storage(tmp_path / "pi.journal")).trials
    stale = [t for t in trials if t.user_attrs.get("stale")]
    assert len(stale) == asked and all(t.state.name == "FAIL" for t in stale)
    assert rec["n_failed_trials"] == 0 and rec["n_stale_trials"] == asked  # redone slots are not failures
    assert study_trials(tmp_path, "pi", "ideal") == reference


@pytest.mark.parametrize("cut", ["torn", "not json"])
def test_a_torn_last_journal_record_is_dropped_and_the_study_goes_on(tmp_path, reference, cut):
    """A kill while a record was appended: half of the journal's last line is left."""
    _study(tmp_path, 4)
    journal = tmp_path / "pi.journal"
    data = journal.read_bytes()
    start = data.rfind(b"\n", 0, len(data) - 1) + 1
    half = data[: start + (len(data) - start) // 2]
    journal.write_bytes(half if cut == "torn" else half + b"\n")
    with pytest.warns(UserWarning, match="torn last record"):
        _study(tmp_path, 5, resume=True)  # a new trial is appended after the cut
    trials = study_trials(tmp_path, "pi", "ideal")
    assert sorted(trials) == [0, 1, 2, 3, 4] and {s: trials[s] for s in reference} == reference
    assert journal.read_bytes().startswith(data[:start])


def test_resume_needs_a_study(tmp_path, capsys):
    cmd = ["tune", "--controller", "pi", "--setting", "ideal", "--trials", "1", "--no-progress", "--resume"]
    assert main([*cmd, "--out", str(tmp_path / "empty")]) == 2
    assert "no study to continue" in capsys.readouterr().err
    assert not (tmp_path / "empty").exists()


def test_resume_after_kill_9_continues_the_same_study(tmp_path):
    n = 12
    cmd = [sys.executable, "-m", "ehagym.cli", "tune", "--controller", "pi", "--setting", "ideal",
           "--trials", str(n), "--seed", "3", "--workers", "1", "--no-progress", *(
               f for s in SMALL_SET for f in ("--set", s))]
    killed = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "--out", str(killed)], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    journal = killed / "pi.journal"
    deadline = time.monotonic() + 240
    n_done = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists():
            try:
                n_done = len(study_trials(killed, "pi", "ideal"))
            except (KeyError, ValueError, OSError):  # the study is being created
                n_done = 0
            if n_done >= 3:
                break
        time.sleep(0.02)
    assert proc.poll() is None, f"the study ended before it could be killed: {proc.stderr.read()!r}"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = study_trials(killed, "pi", "ideal")
    assert 3 <= len(before) < n
    # without --resume the existing study is refused
    assert main([*cmd[3:], "--out", str(killed)]) == 2
    assert main([*cmd[3:], "--out", str(killed), "--resume"]) == 0
    resumed = study_trials(killed, "pi", "ideal")
    assert all(resumed[s] == v for s, v in before.items())
    full = tmp_path / "full"
    assert main([*cmd[3:], "--out", str(full)]) == 0
    assert sorted(resumed) == list(range(n))
    assert resumed == study_trials(full, "pi", "ideal")
    a = json.loads((killed / "pi.study.json").read_text())
    b = json.loads((full / "pi.study.json").read_text())
    assert a["best_params"] == b["best_params"] and a["best_value"] == b["best_value"]


def test_two_trial_smoke_study_through_the_cli(tmp_path, capsys):
    import gymnasium as gym

    from agents.base import make_controller

    out = tmp_path / "smoke"
    rc = main(["tune", "--controller", "qlf_dob", "--setting", "encoder8bit", "--trials", "2", "--seed", "0",
               "--out", str(out), "--no-progress", *(f for s in SMALL_SET for f in ("--set", s))])
    assert rc == 0
    rec = json.loads((out / "qlf_dob.study.json").read_text())
    for key in ("controller", "setting", "n_trials", "sampler", "seed", "objective", "box", "best_params",
                "best_value", "edge_hits", "structural_edges", "train_seeds", "rescore", "wall_time_s"):
        assert key in rec, key
    assert rec["controller"] == "qlf_dob" and rec["setting"] == "encoder8bit" and rec["n_trials"] == 2
    assert rec["best_params"]["m_model"] in ("paper", "reflected")
    assert len(rec["rescore"]) == 2 and rec["best_value"] == min(r["rescore_value"] for r in rec["rescore"])
    env = gym.make("ehagym/HydraulicArm-v0")
    env.reset(seed=0)
    ctrl = make_controller("qlf_dob", env, config=out / "qlf_dob.yaml")
    assert ctrl.actuators[0].config.k1 == pytest.approx(rec["best_params"]["k1"], rel=1e-12)
    assert ctrl.actuators[1].config.K_d == pytest.approx(rec["best_params"]["K_d"], rel=1e-12)
    reflected = list(reflected_masses(load_arm_plant_params()))
    expect = [None, None] if rec["best_params"]["m_model"] == "paper" else reflected
    assert [a.config.m_model for a in ctrl.actuators] == expect
    assert (out / "qlf_dob.journal").is_file()


def test_cli_rejects_bad_input(tmp_path, capsys):
    base = ["tune", "--setting", "ideal", "--trials", "2", "--out", str(tmp_path), "--no-progress"]
    assert main([*base, "--controller", "nope"]) == 2
    assert "valid names" in capsys.readouterr().err
    assert main([*base, "--controller", "pi", "--set", "tune.n_plants=3"]) == 2
    assert "unknown key 'n_plants' in --set section 'tune'; valid keys are" in capsys.readouterr().err
    assert main([*base, "--controller", "pi", "--set", "eval.t_end=3"]) == 2
    err = capsys.readouterr().err
    assert "unknown key 't_end' in --set section 'eval'; valid keys are ['transient']" in err
    assert main([*base, "--controller", "blf_dsc_paper"]) == 2
    assert "no search box" in capsys.readouterr().err


def test_tuning_seeds_are_disjoint_from_evaluation_seeds():
    train = training_plants(n_random=8, episode_length=2.0)
    held = heldout_plants(32, 3.0)
    seeds = [p.seed for p in train] + [p.seed for p in held]
    assert len(set(seeds)) == len(seeds) == 45
    assert [p.name for p in train[:5]] == ["nominal", "heavy", "low_Kq", "stiff", "stiff_low_Kq"]
    check_unregistered(**{"tuning seeds": seeds})
    with pytest.raises(ValueError, match="tuning seeds and evaluation seeds 'randomized_benchmark' overlap"):
        check_unregistered(**{"tuning seeds": [*seeds, 1042]})
    with pytest.raises(ValueError, match="tuning seeds and evaluation seeds 'judging_round' overlap"):
        check_unregistered(**{"tuning seeds": [*seeds, 6000]})
    with pytest.raises(ValueError, match="evaluation seeds 'judging_round' overlap"):
        check_unregistered(**{"tuning seeds": [6199]})
    check_unregistered(**{"tuning seeds": [6200]})
    with pytest.raises(ValueError, match="overlap"):
        check_unregistered(registry={"a_new_benchmark": range(100_000, 100_010)}, **{"tuning seeds": seeds})


def test_edge_hits_and_verdicts(tmp_path):
    box_file = tmp_path / "box.yaml"
    box_file.write_text("params:\n  a: {low: 1.0, high: 1000.0, log: true}\n"
                        "  b: {low: 1.0, high: 1000.0, log: true}\n  m: {choices: [x, y]}\n"
                        "structural_edges:\n  b.high: 'b dt <= 2'\n")
    box = load_box("pi", box_file)
    # 2 % of the log width of [1, 1000] is a factor 1000 ** 0.02 = 1.148
    assert edge_hits({"a": 30.0, "b": 30.0, "m": "x"}, box) == []
    hits = edge_hits({"a": 1.14, "b": 871.0, "m": "x"}, box)
    assert [(h["param"], h["edge"]) for h in hits] == [("a", "low"), ("b", "high")]
    assert hits[0]["inward"] == pytest.approx(2.28) and hits[0]["structural"] is None
    assert hits[1]["inward"] == pytest.approx(435.5) and hits[1]["structural"] == "b dt <= 2"
    assert edge_hits({"a": 1.16, "b": 869.0}, box) == []
    assert edge_verdict("b dt <= 2", None, 0.02) == "structural"
    assert edge_verdict(None, 0.019, 0.02) == "flat"
    assert edge_verdict(None, -0.019, 0.02) == "flat"
    assert edge_verdict(None, 0.021, 0.02) == "unexplained"
    assert edge_verdict(None, -0.05, 0.02) == "unexplained"
    with pytest.raises(ValueError, match="structural edge 'c.high'"):
        box_file.write_text("params:\n  a: {low: 1.0, high: 10.0, log: true}\n"
                            "structural_edges:\n  c.high: x\n")
        load_box("pi", box_file)


def _result(status: str, rmse: float, e_max: float, n_steps: int = 600, tv: float = 0.0,
            xv: float = 0.0) -> EpisodeResult:
    m = ActuatorMetrics(e_max, 0.0, rmse, rmse, 0.0, 0.0, 0.0, 0.0, xv, 0.0, tv)
    acts = (m, m) if status == "ok" else ()
    return EpisodeResult("c", 1, status, None, n_steps, status != "ok", 1.0, True, acts)


def test_objective_terms():
    st = TuneSettings()
    costs = plant_costs([_result("ok", 1e-3, 2e-3, tv=100.0, xv=0.1), _result("ok", 3e-3, 4e-3),
                         _result("failed", 0, 0, n_steps=300), _result("ok", 1.0, 1.0)], st, 600)
    assert costs[0]["cost"] == pytest.approx(1.0 + 0.5 * 2.0)
    assert costs[2]["failed"] and costs[2]["cost"] == pytest.approx(1500.0)
    assert not costs[3]["failed"] and costs[3]["cost"] < st.fail_cost  # capped below a failure
    c = [x["cost"] for x in costs]
    expect = sum(c) / 4 + 0.5 * max(c) + 1e-3 * (100.0 / 3) + 10.0 * (0.1 / 3)
    assert score(costs, st) == pytest.approx(expect)


def test_warm_start_slot_0_is_the_default_config(tmp_path):
    import dataclasses

    import gymnasium as gym

    from agents.base import make_controller

    st = dataclasses.replace(SETTINGS, warm_start=True)
    run_study("pi", "ideal", 2, 0, tmp_path, settings=st, progress=False)
    trials = study_trials(tmp_path, "pi", "ideal")
    assert trials[0][0] == {"k_p": 100.0, "k_i": 15.0}  # configs/controllers/pi.yaml
    # the paper's PI finishes both plants: its score is that of finished plants, below a failure's
    assert 0.0 < trials[0][1] < SETTINGS.fail_cost
    assert trials[1][0] != trials[0][0]
    env = gym.make("ehagym/HydraulicArm-v0")
    env.reset(seed=0)
    for c in ("qlf_dob", "blf_dsc"):
        params = default_params(c, load_box(c))
        assert params["m_model"] == "reflected"
        ref = make_controller(c, env).actuators
        got = make_controller(c, env, config=config_from_params(c, params)).actuators
        for a, b in zip(ref, got, strict=True):
            for k in ("k1", "k2", "k3", "k4", "W1", "W3", "W4", "K_d"):
                assert getattr(a.config, k) == getattr(b.config, k), k
            assert b.config.m_model == pytest.approx(a.config.m_model, rel=1e-5)
            if c == "blf_dsc":
                assert b.config.k_theta == pytest.approx(a.config.k_theta, rel=1e-12)
                assert b.config.tau == a.config.tau


def test_resume_accepts_a_study_made_before_a_settings_field_existed(tmp_path):
    box = load_box("pi")
    meta = study_meta("pi", "ideal", 0, SETTINGS, box, {})
    old = json.loads(json.dumps(meta))
    del old["settings"]["warm_start"]
    study = open_study(tmp_path / "pi.journal", "pi-ideal", meta, resume=False)
    study.set_user_attr("meta", old)
    open_study(tmp_path / "pi.journal", "pi-ideal", meta, resume=True)
    import dataclasses

    other = study_meta("pi", "ideal", 0, dataclasses.replace(SETTINGS, warm_start=False), box, {})
    with pytest.raises(ValueError, match="other settings"):
        open_study(tmp_path / "pi.journal", "pi-ideal", other, resume=True)


def test_the_default_config_is_always_re_scored(tmp_path):
    import dataclasses

    st = dataclasses.replace(SETTINGS, top_k=1)
    rec = run_study("pi", "ideal", 4, 0, tmp_path, settings=st, progress=False)
    trials = study_trials(tmp_path, "pi", "ideal")
    best = min(trials, key=lambda j: (trials[j][1], j))
    slots = [r["slot"] for r in rec["rescore"]]
    assert slots == ([0] if best == 0 else [best, 0])
    assert [r["default"] for r in rec["rescore"]] == [r["slot"] == 0 for r in rec["rescore"]]
    assert rec["default"]["params"] == {"k_p": 100.0, "k_i": 15.0}
    assert rec["best_value"] <= rec["default"]["rescore_value"]
    assert rec["winner_is_default"] == (rec["best_slot"] == 0)
    assert rec["sampler"]["slot_0"] == "default config"


def test_cmaes_study_starts_at_the_default_and_is_reproducible(tmp_path, reference):
    pytest.importorskip("cmaes")
    import dataclasses

    st = dataclasses.replace(SETTINGS, sampler="cmaes")
    rec = run_study("pi", "ideal", 6, 0, tmp_path / "a", settings=st, progress=False)
    run_study("pi", "ideal", 6, 0, tmp_path / "b", settings=st, progress=False)
    a = study_trials(tmp_path / "a", "pi", "ideal")
    assert a == study_trials(tmp_path / "b", "pi", "ideal")
    assert a[0][0] == {"k_p": 100.0, "k_i": 15.0}
    assert rec["sampler"]["name"] == "CmaEsSampler"
    assert len({tuple(sorted(v[0].items())) for v in a.values()}) == 6  # six distinct points
    assert [a[j] for j in range(4)] != [reference[j] for j in range(4)]  # not the TPE study
    with pytest.raises(ValueError, match="tune.sampler must be one of"):
        TuneSettings(sampler="random")
    with pytest.raises(ValueError, match="needs tune.warm_start=true"):
        TuneSettings(sampler="cmaes", warm_start=False)


def test_resume_compares_the_batch_the_slots_were_asked_in(tmp_path):
    """A study made with ``batch=2`` resumes with ``batch=0`` and 2 workers, and back; others refused."""
    import dataclasses

    box = load_box("pi")

    def meta(batch_setting: int, batch: int) -> dict:
        m = study_meta("pi", "ideal", 0, dataclasses.replace(SETTINGS, batch=batch_setting), box, {})
        m["batch"] = batch
        return m

    open_study(tmp_path / "pi.journal", "pi-ideal", meta(2, 2), resume=False)
    open_study(tmp_path / "pi.journal", "pi-ideal", meta(0, 2), resume=True)
    open_study(tmp_path / "pi.journal", "pi-ideal", meta(2, 2), resume=True)
    with pytest.raises(ValueError, match="other settings"):
        open_study(tmp_path / "pi.journal", "pi-ideal", meta(0, 1), resume=True)
    open_study(tmp_path / "zero.journal", "pi-ideal", meta(0, 2), resume=False)
    open_study(tmp_path / "zero.journal", "pi-ideal", meta(2, 2), resume=True)
