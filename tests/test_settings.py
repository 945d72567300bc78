"""The run settings of ``ehagym train`` and ``ehagym tune``: pydantic, one error type naming the field."""

from __future__ import annotations

import dataclasses

import pytest

from agents.residual.config import CONFIG_DIR, PolicySettings, TrainSettings, load_config
from agents.residual.wrapper import ResidualSettings
from ehagym.evaluation.tuning.objective import TuneSettings
from ehagym.spec import SpecError


@pytest.mark.parametrize(("item", "field", "allowed"), [
    ("train.total_timesteps=0", "total_timesteps", "ge 1"),
    ("train.n_envs=2.5", "n_envs", "int"),
    ("train.seed=-1", "seed", "ge 0"),
    ("train.normalize_obs=3", "normalize_obs", "boolean"),
    ("train.eval_seeds=[100000]", "eval_seeds", "disjoint"),
    ("train.eval_episodes=50", "eval_episodes", "at most the number of eval_seeds"),
    ("train.train_seeds=5", "train_seeds", "range"),
    ("policy.net_arch=[]", "net_arch", "at least 1"),
    ("policy.net_arch=[64, 0]", "net_arch.1", "ge 1"),
    ("policy.action_noise=-0.1", "action_noise", "ge 0"),
    ("residual.scale=3", "scale", "le 2"),
    ("residual.error_scale=0", "error_scale", "gt 0"),
    ("residual.rate_weight=-1", "rate_weight", "ge 0"),
])
def test_train_settings_errors_name_the_field_and_range(item, field, allowed):
    with pytest.raises(SpecError) as err:
        load_config(CONFIG_DIR / "residual_sac.yaml", [item])
    section = item.split(".")[0]
    msg = str(err.value)
    assert f"invalid {section}:" in msg and f"  {field}:" in msg and allowed in msg


def test_config_algo_and_env_sections_are_checked_by_the_model():
    from agents.residual.config import from_dict

    with pytest.raises(SpecError, match=r"invalid config:\n  algo: Input should be 'sac', 'td3' or 'ppo'"):
        load_config(CONFIG_DIR / "residual_sac.yaml", ["algo=dqn"])
    assert load_config(CONFIG_DIR / "residual_sac.yaml", ["algo=PPO"]).algo == "ppo"
    with pytest.raises(SpecError, match=r"env: .*unknown key\(s\) \['idd'\]; valid keys are \['id'"):
        from_dict({"env": {"idd": 1}})
    cfg = from_dict({})
    assert cfg.env == {"id": "ehagym/HydraulicArm-v0", "kwargs": {}} and cfg.algo_kwargs == {}
    with pytest.raises(SpecError, match="algo_kwargs"):
        from_dict({"algo_kwargs": [1]})


def test_settings_are_frozen_pydantic_dataclasses_with_the_old_fields():
    cfg = load_config(CONFIG_DIR / "residual_sac.yaml", ["train.total_timesteps=500"])
    assert cfg.train.total_timesteps == 500 and cfg.policy.net_arch == (64, 64)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.train.total_timesteps = 3
    names = {f.name for f in dataclasses.fields(TrainSettings)}
    assert {"total_timesteps", "train_seeds", "eval_seeds", "out"} <= names
    assert cfg.to_dict()["policy"]["net_arch"] == [64, 64]
    assert PolicySettings(net_arch=[32]).net_arch == (32,)
    assert ResidualSettings.from_dict({"scale": 0.5}).scale == 0.5
    with pytest.raises(SpecError, match="valid keys are .*scale"):
        ResidualSettings.from_dict({"scal": 0.5})


@pytest.mark.parametrize(("data", "field", "allowed"), [
    ({"top_k": 0}, "top_k", "ge 1"),
    ({"corners": 1}, "corners", "boolean"),
    ({"w_tv": -1.0}, "w_tv", "ge 0"),
    ({"episode_length": float("inf")}, "episode_length", "finite"),
    ({"transient": 3.0}, "rescore_length", "shorter than episode_length"),
    ({"foo": 1}, "tune: unknown key(s) ['foo']", "valid keys are"),
])
def test_tune_settings_errors_name_the_field(data, field, allowed):
    with pytest.raises(SpecError) as err:
        TuneSettings.from_dict(data)
    assert field in str(err.value) and allowed in str(err.value)
    assert TuneSettings.from_dict({}) == TuneSettings()
