"""The scenario spec (``ehagym.spec``): one declaration of the env settings, YAML, errors, one parser."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ehagym  # noqa: F401 - registers the ids
from ehagym import spec as spec_mod
from ehagym.envs.arm_env import HydraulicArmEnv
from ehagym.envs.eha_env import EHAEnv
from ehagym.physics.coupled import load_arm_plant_params
from ehagym.physics.params import EHAParams
from ehagym.spec import ArmSpec, EHASpec, SpecError, load_spec

EHA, ARM = "ehagym/EHA-v0", "ehagym/HydraulicArm-v0"
ROOT = Path(__file__).resolve().parents[1]

#: Non-default settings touching every section (each env's own names for the plant and the load).
COMMON = {
    "episode_length": 0.12,
    "control_period": 2e-3,
    "randomize": True,
    "sensors": "bench",
    "reward_weights": {"tracking": 2.0, "error_scale": 0.005},
    "k_c1": 2e-3,
    "x3bar_margin": 2e5,
    "terminate_on": ["non_finite", "end_stop"],
    "impact_speed": 0.04,
    "start": "rest",
}
KWARGS = {
    EHA: {**COMMON, "reference": "chirp", "load": {"type": "constant", "value": 150.0},
          "params": {"b": 2500.0}},
    ARM: {**COMMON, "reference": "random",
          "randomization": {"preset": "paper_bounds", "m_payload": [0.8, 1.2]},
          "tip_load": {"type": "vector", "components": [{"type": "constant", "value": 1.0},
                                                        {"type": "constant", "value": -2.0}]}},
}
SPECS = {EHA: EHASpec, ARM: ArmSpec}


def _rollout(env, n_act: int, seed: int = 3) -> list[np.ndarray]:
    """Observations, rewards and true errors of one episode under seeded random actions."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = [obs, info["e"]]
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(rng.uniform(-0.3, 0.3, n_act).astype(np.float32))
        out += [obs, np.array([r]), info["e"], info["true_state"]]
        done = term or trunc
    return out


def _same(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return len(a) == len(b) and all(
        x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, b, strict=True)
    )


@pytest.mark.parametrize("env_id", [EHA, ARM])
def test_kwargs_spec_yaml_and_env_spec_give_bit_identical_episodes(env_id, tmp_path):
    kw = KWARGS[env_id]
    n = 1 if env_id == EHA else 2
    by_kw = gym.make(env_id, **kw)
    ref = _rollout(by_kw, n)
    spec = SPECS[env_id].from_kwargs(**kw)
    spec.to_yaml(tmp_path / "s.yaml")
    by_spec = gym.make(env_id, spec=spec)
    by_yaml = gym.make(env_id, spec=load_spec(tmp_path / "s.yaml"))
    by_dict = gym.make(env_id, spec=spec.to_dict())
    again = gym.make(by_spec.spec)  # Gymnasium's EnvSpec of an env made from a scenario spec
    for env in (by_spec, by_yaml, by_dict, again):
        assert env.unwrapped.config == by_kw.unwrapped.config
        assert _same(_rollout(env, n), ref)
    # a spec plus a keyword override == the keywords alone
    base = SPECS[env_id].from_kwargs(**{k: v for k, v in kw.items() if k != "episode_length"})
    assert _same(_rollout(gym.make(env_id, spec=base, episode_length=kw["episode_length"]), n), ref)
    # and the rollout depends on the settings (the comparison can fail)
    assert not _same(_rollout(gym.make(env_id, **{**kw, "k_c1": 3e-3, "reward_weights": None}), n), ref)


@pytest.mark.parametrize("env_id", [EHA, ARM])
def test_vector_env_takes_the_spec(env_id):
    kw = KWARGS[env_id]
    spec = SPECS[env_id].from_kwargs(**kw)
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", spec=spec)
    assert venv.unwrapped._cfg == spec
    obs, info = venv.reset(seed=11)
    for i in range(2):
        single = gym.make(env_id, **kw)
        o, _ = single.reset(seed=11 + i)
        assert np.array_equal(obs[i], o)
    venv2 = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", **kw)
    assert venv2.unwrapped._cfg == spec


def test_defaults_are_the_documented_ones():
    s = EHASpec()
    i = s.integration
    assert (i.control_period, s.termination.episode_length, i.substep) == (1e-3, 10.0, None)
    assert (i.backend, i.integrator, s.plant.start) == ("numba", "adaptive", "reference")
    assert EHASpec.from_kwargs(backend="auto").integration.backend == "numba"
    assert (s.reward.k_c1, s.reward.x3bar_margin, s.termination.end_stop_tolerance) == (1e-3, 1e5, 1e-4)
    assert (s.termination.impact_speed, s.termination.cavitation_pressure) == (0.05, -0.5e5)
    assert s.termination.terminate_on == ("end_stop", "cavitation", "non_finite")
    assert (s.reference, s.load, s.plant.randomize, s.sensors.ideal) == ("paper", None, False, True)
    assert not s.effects.on
    assert s.max_steps == 10_000 and ArmSpec().plant.params is None


@pytest.mark.parametrize("env_id", [EHA, ARM])
def test_yaml_round_trip(env_id, tmp_path):
    cls = SPECS[env_id]
    refs = [{"type": "sine", "amplitude": 0.01, "frequency": 0.5}] * cls.n_actuators
    plant = {"params": EHAParams(b=1800.0)} if env_id == EHA else {"plant": load_arm_plant_params()}
    for s in (cls(), cls.from_kwargs(**KWARGS[env_id]), cls.from_kwargs(reference=refs, substep=1e-5),
              cls.from_kwargs(**plant)):
        text = s.to_yaml(tmp_path / "s.yaml")
        assert cls.from_yaml_text(text) == s
        assert load_spec(tmp_path / "s.yaml") == s
        assert cls.from_dict(s.to_dict()) == s
    # a hand-written file: only the sections it changes
    (tmp_path / "h.yaml").write_text(
        f"env: {env_id}\nplant: {{randomize: true}}\nsensors: encoder8bit\n"
        "termination: {episode_length: 2.0, terminate_on: [cavitation]}\n", encoding="utf-8")
    assert load_spec(tmp_path / "h.yaml") == cls.from_kwargs(
        randomize=True, sensors="encoder8bit", episode_length=2.0, terminate_on="cavitation")


def test_yaml_names_its_env(tmp_path):
    (tmp_path / "s.yaml").write_text(EHASpec().to_yaml(), encoding="utf-8")
    with pytest.raises(SpecError, match="this is a ehagym/HydraulicArm-v0 spec"):
        ArmSpec.from_yaml_text((tmp_path / "s.yaml").read_text(encoding="utf-8"))
    (tmp_path / "n.yaml").write_text("plant: {}\n", encoding="utf-8")
    with pytest.raises(SpecError, match="'env' key"):
        load_spec(tmp_path / "n.yaml")


#: (keyword arguments, message): the dotted field, the argument and the allowed range or choices.
BAD = [
    ({"control_period": -1e-3}, r"integration\.control_period \(argument control_period\): Input should be "
                                r"greater than 0; got -0\.001 \(allowed: gt 0\.0\)"),
    ({"episode_length": float("nan")},
     r"termination\.episode_length \(argument episode_length\): Input should be a finite number"),
    ({"backend": "gpu"}, r"integration\.backend \(argument backend\): Input should be 'numba'; got 'gpu'"),
    ({"start": "middle"}, r"plant\.start \(argument start\): Input should be 'reference' or 'rest'"),
    ({"sensors": {"encoder_bits": 40}},
     r"sensors\.encoder_bits \(argument sensors\): Input should be less than or equal to 32; got 40 "
     r"\(allowed: le 32\)"),
    ({"sensors": "noisy"}, r"sensors: unknown sensors preset 'noisy'; choose one of"),
    ({"reward_weights": {"tracking": -1}},
     r"reward\.weights\.tracking \(argument reward_weights\): Input should be greater than or equal to 0; "
     r"got -1 \(allowed: ge 0\.0\)"),
    ({"reward_weights": {"trackin": 1}},
     r"reward\.weights\.trackin \(argument reward_weights\): Unexpected keyword argument"),
    ({"x3bar_margin": -1.0}, r"reward\.x3bar_margin \(argument x3bar_margin\): .*greater than or equal to 0"),
    ({"randomize": "wide"}, r"plant\.randomize \(argument randomize\): randomize must be a bool or a "
                            r"randomization preset \['default', 'paper_bounds'\], got 'wide'"),
    ({"reference": "zigzag"}, r"reference: unknown reference preset 'zigzag'; "
                              r"valid presets are \['paper'"),
    ({"terminate_on": ["end_stops"]}, r"termination\.terminate_on\.0 \(argument terminate_on\): Input should "
                                      r"be 'end_stop', 'cavitation' or 'non_finite'"),
    ({"episode_length": 1e-4}, r"termination\.episode_length \(0\.0001 s\) must be at least one "
                               r"integration\.control_period \(0\.001 s\)"),
    ({"frobnicate": 1}, r"unknown argument\(s\) \['frobnicate'\]; valid ones are \['backend', "),
]


@pytest.mark.parametrize("env_id", [EHA, ARM])
@pytest.mark.parametrize(("kwargs", "message"), BAD)
def test_bad_values_name_the_field_and_the_range(env_id, kwargs, message, tmp_path):
    for make in (
        lambda: gym.make(env_id, **kwargs),
        lambda: gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", **kwargs),
    ):
        with pytest.raises(SpecError, match=message):
            make()
    assert issubclass(SpecError, ValueError)
    if "frobnicate" in kwargs:
        return
    # the same field from a YAML file gives the same message
    good = SPECS[env_id]().to_dict()
    path = SPECS[env_id].kwarg_paths()[next(iter(kwargs))]
    sec = good if len(path) == 1 else good[path[0]]
    sec[path[-1]] = next(iter(kwargs.values()))
    (tmp_path / "bad.yaml").write_text(__import__("yaml").safe_dump(good), encoding="utf-8")
    with pytest.raises(SpecError, match=message):
        load_spec(tmp_path / "bad.yaml")


def test_arm_specific_fields_are_checked():
    with pytest.raises(SpecError, match=r"plant\.randomization: randomize='default' and randomization preset "
                                        r"'paper_bounds' disagree"):
        gym.make(ARM, randomize="default", randomization="paper_bounds")
    with pytest.raises(SpecError, match=r"load \(argument tip_load\): load 'type' must be one of"):
        gym.make(ARM, tip_load={"kind": "gust"})
    with pytest.raises(SpecError, match=r"load \(argument tip_load\): tip_load: a load of two components"):
        gym.make(ARM, tip_load={"type": "constant", "value": 1.0})
    with pytest.raises(SpecError, match=r"load: EHA-v0: the load must be a scalar"):
        gym.make(EHA, load={"type": "vector", "components": [{"type": "constant", "value": 1.0}] * 2})
    with pytest.raises(SpecError, match=r"reference: need one reference per actuator \(2\)"):
        gym.make(ARM, reference=[{"type": "sine", "amplitude": 0.01, "frequency": 1.0}])


def _arguments_section(cls: type) -> str:
    doc = cls.__doc__ or ""
    return doc[doc.index("## Arguments"):doc.index("## Vectorized environment")]


def test_env_docstrings_document_exactly_the_spec_arguments():
    rows = re.findall(r"^\s*\| `(\w+)`", _arguments_section(EHAEnv), flags=re.M)
    assert sorted(rows) == sorted([*EHASpec.kwarg_paths(), "render_mode", "spec"])
    arm = _arguments_section(HydraulicArmEnv)
    named = set(re.findall(r"`(\w+)`", arm))
    assert set(ArmSpec.kwarg_paths()) | {"render_mode", "spec"} <= named
    assert set(ArmSpec.kwarg_paths()) - set(EHASpec.kwarg_paths()) == {"tip_load", "randomization", "plant"}


def test_one_settings_config_and_error_type():
    from agents.base import CONFIG_CFG
    from agents.residual.config import ConfigError
    from ehagym.cli import CLIError
    from ehagym.physics.params import CONFIG, ParameterError

    assert CONFIG_CFG is CONFIG and ConfigError is SpecError and CLIError is SpecError
    assert ParameterError is SpecError
    copies = [str(p.relative_to(ROOT)) for d in ("ehagym", "agents") for p in (ROOT / d).rglob("*.py")
              if "ConfigDict(" in p.read_text(encoding="utf-8")]
    assert copies == ["ehagym/physics/params.py"]


# ---- the one --set parser ---------------------------------------------------------------------------


def _cli_error(capsys, argv: list[str]) -> str:
    from ehagym.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    return err.split(": error: ", 1)[1].strip()


def _train_error(item: str) -> str:
    from agents.residual.config import CONFIG_DIR, load_config

    with pytest.raises(SpecError) as exc:
        load_config(CONFIG_DIR / "residual_sac.yaml", [item])
    return str(exc.value)


def test_every_command_parses_set_with_the_one_parser(tmp_path, capsys):
    evaluate = ["evaluate", "--env", ARM, "--controllers", "pi", "--episodes", "1",
                "--out", str(tmp_path / "e"), "--no-progress"]
    reproduce = ["reproduce", "--out", str(tmp_path / "r"), "--no-progress"]
    tune = ["tune", "--controller", "pi", "--setting", "ideal", "--trials", "1", "--out", str(tmp_path / "t"),
            "--no-progress"]

    def each(item: str, train_item: str | None = None) -> list[str]:
        return [*(_cli_error(capsys, [*cmd, "--set", item]) for cmd in (evaluate, reproduce, tune)),
                _train_error(train_item or item)]

    # a malformed item: word for word the same from all four commands
    msgs = each("novalue")
    assert msgs == ["--set expects key=value, got 'novalue'"] * 4
    for m in each(".k=1"):
        assert re.fullmatch(r"--set key '\.k' must be section\.key with section one of \['env', .*\]", m)
    # an unknown env argument: the same message and the same valid keys (the arm's spec)
    msgs = each("env.episode_lenght=1", "env.kwargs.episode_lenght=1")
    valid = sorted([*ArmSpec.kwarg_paths(), "max_episode_steps", "render_mode", "spec"])
    for m in msgs[:3]:
        assert m == f"unknown key 'episode_lenght' in --set section 'env'; valid keys are {valid}"
    assert msgs[3] == f"unknown key 'episode_lenght' in --set section 'env.kwargs'; valid keys are {valid}"
    # an unknown section names the command's own sections
    for m in each("bogus.k=1"):
        assert re.fullmatch(r"unknown --set section 'bogus' in 'bogus\.k=1'; valid sections are \[.*'env'.*]",
                            m)


def test_parse_overrides_nests_checks_and_merges():
    out = spec_mod.parse_overrides(
        ["env.randomization.m_payload=[0.5, 2.0]", "env.sensors=encoder8bit", "pi.k_p=3", "algo=td3"],
        {"env": ["randomization", "sensors"], "pi": None}, bare=("algo",), into={"env": {"sensors": "ideal"}})
    assert out == {"env": {"randomization": {"m_payload": [0.5, 2.0]}, "sensors": "encoder8bit"},
                   "pi": {"k_p": 3}, "algo": "td3"}
    with pytest.raises(SpecError, match=r"cannot set env\.sensors\.x: 'env\.sensors' is already a value"):
        spec_mod.parse_overrides(["env.sensors=a", "env.sensors.x=1"], {"env": None})
    with pytest.raises(SpecError, match=r"unknown key 'b' in --set section 'env\.a'; valid keys are \['c'\]"):
        spec_mod.parse_overrides(["env.a.b=1"], {"env": {"a": ["c"]}})
