"""The env step's effect stages (valve dead band and hysteresis, actuation and measurement delays).

Each is checked against an independent transcription: the plain env (every effect off) driven by
the command the stage should give, or read with the delay the stage should apply. A 1 % change of
each effect's coefficient moves the trajectory by more than the comparison's tolerance.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ehagym  # noqa: F401
from ehagym.scenario.effects import EffectsConfig, effects_config
from ehagym.spec import ArmSpec, SpecError

ARM = "ehagym/HydraulicArm-v0"
N = 400
KW: dict[str, Any] = {"episode_length": 1.0, "sensors": "bench"}


def _actions(n: int = N, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # slow sweeps through zero with small steps: the command crosses the dead band and reverses
    t = np.arange(n) * 1e-3
    base = np.stack([0.02 * np.sin(2 * np.pi * 3 * t), -0.015 * np.sin(2 * np.pi * 2 * t + 0.4)], axis=1)
    return base + 0.003 * rng.standard_normal((n, 2))


def _run(actions: np.ndarray, seed: int = 4, **kw: Any) -> tuple[list[dict[str, Any]], np.ndarray]:
    env = gym.make(ARM, **{**KW, **kw})
    _, info0 = env.reset(seed=seed)
    infos = [info0]
    for a in actions:
        _, _, term, trunc, info = env.step(a)
        infos.append(info)
        assert not (term or trunc)
    env.close()
    return infos, np.array([i["true_state"] for i in infos[1:]])


def _hold(infos0: dict[str, Any]) -> np.ndarray:
    """The normalized holding command of the reset state (the stages' initial command)."""
    return np.asarray(infos0["u"], dtype=float) / 10.0


def _dead_band(u: np.ndarray, db: float) -> np.ndarray:
    return np.where(u > db, u - db, np.where(u < -db, u + db, 0.0))


def _play(u: np.ndarray, h: float, out0: np.ndarray) -> np.ndarray:
    out = out0.copy()
    res = np.empty_like(u)
    for k in range(len(u)):
        out = np.where(u[k] > out + h / 2, u[k] - h / 2, np.where(u[k] < out - h / 2, u[k] + h / 2, out))
        res[k] = out
    return res


def test_defaults_are_off_and_bad_values_name_the_field():
    assert not ArmSpec().effects.on and not effects_config("none").on
    assert EffectsConfig(actuation_delay=1).on
    with pytest.raises(SpecError, match=r"effects\.dead_band.*greater than or equal to 0"):
        gym.make(ARM, effects={"dead_band": -0.1})
    with pytest.raises(ValueError, match="unknown effects preset 'nope'"):
        gym.make(ARM, effects="nope")


def test_actuation_delay_is_the_plain_env_with_the_commands_shifted():
    a = _actions()
    for d in (1, 3):
        infos, x = _run(a, effects={"actuation_delay": d})
        hold = _hold(infos[0])
        shifted = np.concatenate([np.tile(hold, (d, 1)), a[:-d]])
        _, x_ref = _run(shifted)
        np.testing.assert_array_equal(x, x_ref)
        # the command the controller gave is what `u` reports; the valve got the delayed one
        np.testing.assert_allclose(infos[5]["u"], np.clip(a[4], -1, 1) * 10.0, rtol=0, atol=0)


def test_dead_band_and_hysteresis_are_the_plain_env_with_the_transformed_command():
    a = _actions()
    db, h = 0.05, 0.03
    infos, x = _run(a, effects={"dead_band": db, "hysteresis": h})
    u = np.clip(a, -1, 1) * 10.0
    u_valve = _dead_band(_play(u, h, _hold(infos[0]) * 10.0), db)
    _, x_ref = _run(u_valve / 10.0)
    # the command's last-bit rounding (u / u_max * u_max) is all that differs; the adaptive
    # stepping carries it to about 1e-8 of each state's range
    tol = 1e-6 * np.max(np.abs(x_ref), axis=0)
    assert np.all(np.abs(x - x_ref) <= tol)
    # a 1 % change of either coefficient is far outside that tolerance
    for kw in ({"dead_band": 1.01 * db, "hysteresis": h}, {"dead_band": db, "hysteresis": 1.01 * h}):
        _, x_1 = _run(a, effects=kw)
        assert np.max(np.abs(x_1 - x) / tol) > 10.0


def test_measurement_delay_shows_the_readings_of_earlier_periods():
    a = _actions()
    ref_infos, x_ref = _run(a)
    for d in (1, 2):
        infos, x = _run(a, effects={"measurement_delay": d})
        np.testing.assert_array_equal(x, x_ref)  # the plant is not touched
        for k in range(len(infos)):
            src = ref_infos[max(k - d, 0)]["measured"]
            for key in ("y", "ydot", "p_a", "p_b"):
                np.testing.assert_array_equal(infos[k]["measured"][key], src[key], err_msg=f"{key} k={k}")


def test_the_vector_env_gives_the_single_envs_numbers_with_every_stage_on():
    fx = {"dead_band": 0.04, "hysteresis": 0.02, "actuation_delay": 2, "measurement_delay": 1}
    a = _actions(200)
    singles = [_run(a[:200], seed=s, effects=fx)[1] for s in (11, 12)]
    venv = gym.make_vec(ARM, num_envs=2, vectorization_mode="vector_entry_point", effects=fx, **KW)
    venv.reset(seed=[11, 12])
    xs = []
    for k in range(200):
        _, _, _, _, info = venv.step(np.stack([a[k], a[k]]))
        xs.append(info["true_state"])
    venv.close()
    xs = np.array(xs)
    for i in range(2):
        np.testing.assert_array_equal(xs[:, i], singles[i])


def test_the_arm_env_steps_the_plant_effects_as_the_physics_kernels_do():
    from ehagym.physics import arm_kernels
    from ehagym.physics.coupled import pack_arm
    from ehagym.physics.effects import PlantEffects

    fx = {"coulomb_force": 30.0, "static_force": 40.0, "spool_frequency": 377.0, "pump_flow": 1e-4}
    a = _actions(60)
    env = gym.make(ARM, **{**KW, "effects": fx})
    _, info = env.reset(seed=5)
    x = np.asarray(info["true_state"], dtype=float)
    assert x.shape == (13,) and x[10] == x[11] == 0.0  # spool velocities, then the supply pressure
    core = env.unwrapped._sim
    P = pack_arm(core.episodes[0].params, PlantEffects(**fx))
    st = core.stepper
    for k in range(len(a)):
        _, _, _, _, info = env.step(a[k])
        u = np.clip(a[k], -1, 1) * 10.0
        f_tip = np.asarray(info["load_force"], dtype=float)
        x = arm_kernels.arm_step(x, u, f_tip, P, st.dt, st.n_sub, st.tol)
        np.testing.assert_array_equal(info["true_state"], x, err_msg=f"step {k}")
    env.close()
    with pytest.raises(SpecError, match="modelled for\\s+ehagym/HydraulicArm-v0 only"):
        gym.make("ehagym/EHA-v0", effects={"coulomb_force": 10.0})
