"""Slots of every committed study journal, replayed through the batched harness, give their stored values."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest

from ehagym.evaluation.tuning.box import config_from_params
from ehagym.evaluation.tuning.objective import Evaluator, TuneSettings
from ehagym.evaluation.tuning.plants import Plant
from ehagym.evaluation.tuning.study import journal_storage

ROOT = Path(__file__).resolve().parents[1]
_FOUND = [*ROOT.glob("configs/**/*.journal"), *ROOT.glob("benchmarks/results/**/*.journal")]
JOURNALS = sorted(p for p in _FOUND
                  if p.with_suffix(".study.json").is_file())


#: Journals recorded before a later change of their law's code (the QLF-DOB and BLF-DSC kernels):
#: slot 0, the law's default config, scores differently under the code of today, with the harness
#: before the batched loop as with it, while the PI studies of the same folders replay. Kept as the
#: history they document; checked not to replay, so a journal that replays again leaves this list.
EARLIER_LAWS = {f"benchmarks/results/tuning/{p}.journal" for p in (
    "ideal_cold/qlf_dob", "ideal_cold/blf_dsc", "ideal_warm/qlf_dob", "ideal_warm/blf_dsc",
    "sampler_comparison/cmaes/blf_dsc", "sampler_comparison/tpe/blf_dsc")}
PARAMS = [pytest.param(p, id=str(p.relative_to(ROOT))) for p in JOURNALS]


def test_every_journal_is_replayed():
    assert len(JOURNALS) >= 20
    assert EARLIER_LAWS <= {str(p.relative_to(ROOT)) for p in JOURNALS}
    assert all("configs/" not in p for p in EARLIER_LAWS)  # every promoted study replays


@pytest.mark.parametrize("journal", PARAMS)
def test_journal_slots_replay_to_their_stored_values(journal, tmp_path):
    import optuna

    rec = json.loads(journal.with_suffix(".study.json").read_text())
    copy = tmp_path / journal.name  # Optuna's journal backend may take a lock beside the file
    shutil.copy(journal, copy)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    study = optuna.load_study(study_name=f"{rec['controller']}-{rec['setting']}",
                              storage=journal_storage(copy))
    trials = {int(t.user_attrs["slot"]): t for t in study.get_trials(deepcopy=False)
              if t.state.name == "COMPLETE"}
    best = min(trials, key=lambda s: (trials[s].value, s))
    slots = sorted({min(trials), best, sorted(trials)[len(trials) // 2]})
    obj = rec["objective"]
    settings = TuneSettings.from_dict(obj["settings"])
    plants = [Plant(p["name"], p["env_kwargs"], int(p["seed"])) for p in obj["train_plants"]]
    ev = Evaluator(rec["controller"], rec["setting"], settings, 1, "local", None, obj["env_overrides"])
    try:
        configs = {f"slot_{s}": config_from_params(rec["controller"], trials[s].params) for s in slots}
        values = ev.run(configs, plants, settings.episode_length)
    finally:
        ev.close()
    got = {s: (values[f"slot_{s}"], [round(c["cost"], 9) for c in ev.last_costs[f"slot_{s}"]]) for s in slots}
    stored = {s: (trials[s].value, trials[s].user_attrs["plant_costs"]) for s in slots}
    if str(journal.relative_to(ROOT)) in EARLIER_LAWS:
        assert got[min(trials)] != stored[min(trials)]  # the default config of the law scores otherwise now
    else:
        assert got == stored
