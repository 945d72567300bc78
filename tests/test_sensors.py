"""Sensor models: the paper's 8-bit encoder, pressure noise, filtered differentiation; off by default."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ehagym  # noqa: F401
from ehagym.physics import arm
from ehagym.scenario import sensors as S

MOUNT = S.EHA_ENCODER_MOUNT


def _bank(cfg: S.SensorConfig, n: int = 1, dt: float = 1e-3) -> S.SensorBank:
    return S.SensorBank(cfg, n, 1, dt, (MOUNT,))


def test_ideal_by_default() -> None:
    assert S.sensor_config(None).ideal and S.SensorConfig().ideal
    bank = _bank(S.SensorConfig())
    bank.reset(0, 1, np.array([0.01]), np.array([0.1]))
    y, v, pa, pb = (np.array([[x]]) for x in (0.0123, -0.2, 3e6, 1e6))
    m = bank.measure(y, v, pa, pb)
    for key, val in zip(("y", "ydot", "p_a", "p_b"), (y, v, pa, pb), strict=True):
        assert np.array_equal(m[key], val)


def test_encoder_resolution_matches_the_paper() -> None:
    cfg = S.PRESETS["encoder8bit"]
    res = cfg.encoder_resolution
    assert math.degrees(res) == pytest.approx(360 / 256)
    # the paper's estimate: sqrt(a^2 + b^2 + 2ab sin(1.4 deg)) - sqrt(a^2 + b^2) = 1.1 mm
    a, b = 0.322, 0.045
    paper = math.sqrt(a * a + b * b + 2 * a * b * math.sin(math.radians(1.4))) - math.sqrt(a * a + b * b)
    assert paper == pytest.approx(1.1e-3, abs=0.05e-3)
    # one count over the usable stroke is 0.7-1.1 mm of cylinder travel
    q = np.linspace(-0.6, 0.6, 1001)
    y = arm.mount_length(q, MOUNT) - MOUNT.L_mid
    inside = np.abs(y) <= 0.029
    count = arm.mount_lever(q, MOUNT)[inside] * res
    assert 0.6e-3 < count.min() and count.max() < 1.15e-3


def test_encoder_quantizes_to_counts() -> None:
    cfg = S.SensorConfig(encoder=True)
    bank = _bank(cfg)
    bank.reset(0, 7, np.array([0.0]), np.array([0.0]))
    y = np.linspace(-0.029, 0.029, 2001)[:, None]
    envs = np.zeros(len(y), dtype=int)
    m = bank.measure(y, np.zeros_like(y), np.zeros_like(y), np.zeros_like(y), envs=envs, advance=False)
    err = m["y"] - y
    half_count = 0.5 * arm.mount_lever(np.zeros(1), MOUNT)[0] * cfg.encoder_resolution
    assert np.abs(err).max() <= half_count * 1.01
    assert np.abs(err).max() > 0.4 * half_count  # really quantized, not a tiny error
    assert len(np.unique(np.round(m["y"], 12))) < 80  # about 58 mm / 0.9 mm levels
    # the measured angle lies on the episode's grid q = res * (integer - phase)
    s = ((MOUNT.L_mid + m["y"]) ** 2 - MOUNT.a**2 - MOUNT.b**2) / (2 * MOUNT.a * MOUNT.b)
    q_meas = np.arcsin(s) - MOUNT.offset
    frac = (q_meas / cfg.encoder_resolution + bank._phase[0, 0]) % 1.0
    assert np.all(np.minimum(frac, 1 - frac) < 1e-6)  # on the grid of the episode's phase


def test_pressure_noise_statistics_and_determinism() -> None:
    cfg = S.SensorConfig(pressure_noise=True, pressure_noise_std=4e4)
    samples = []
    for seed in (3, 3, 4):
        bank = _bank(cfg)
        bank.reset(0, seed, np.array([0.0]), np.array([0.0]))
        vals = [
            bank.measure(*(np.array([[v]]) for v in (0.0, 0.0, 2e6, 1e6)))["p_a"][0, 0] for _ in range(3000)
        ]
        samples.append(np.array(vals) - 2e6)
    assert np.array_equal(samples[0], samples[1]) and not np.array_equal(samples[0], samples[2])
    assert samples[0].std() == pytest.approx(4e4, rel=0.06)
    assert abs(samples[0].mean()) < 4e4 * 4 / math.sqrt(3000)


def test_velocity_by_filtered_differentiation() -> None:
    dt, fc = 1e-3, 30.0
    cfg = S.SensorConfig(velocity_filter=True, velocity_cutoff=fc)
    bank = _bank(cfg, dt=dt)
    w = 2 * np.pi * 0.7
    bank.reset(0, 0, np.array([0.0]), np.array([0.029 * w]))
    alpha = 1 - math.exp(-2 * math.pi * fc * dt)
    v_ref, y_prev = 0.029 * w, 0.0
    for k in range(1, 2001):
        y = 0.029 * math.sin(w * k * dt)
        m = bank.measure(*(np.array([[v]]) for v in (y, 99.0, 0.0, 0.0)))  # the true velocity is ignored
        v_ref += alpha * ((y - y_prev) / dt - v_ref)
        y_prev = y
        assert m["ydot"][0, 0] == pytest.approx(v_ref, rel=1e-12, abs=1e-15)
    # a first-order lag of about 1 / (2 pi fc) s: small against the signal
    assert abs(m["ydot"][0, 0] - 0.029 * w * math.cos(w * 2000 * dt)) < 0.03 * 0.029 * w


def test_config_errors_name_the_key() -> None:
    with pytest.raises(ValueError, match="gps"):
        S.sensor_config({"gps": True})
    with pytest.raises(ValueError, match="preset"):
        S.sensor_config("perfect")
    with pytest.raises(ValueError, match="encoder_bits"):
        S.SensorConfig(encoder_bits=0)
    with pytest.raises(ValueError, match="velocity_cutoff"):
        S.SensorConfig(velocity_cutoff=-1.0)


@pytest.mark.parametrize("env_id", ["ehagym/EHA-v0", "ehagym/HydraulicArm-v0"])
def test_env_measured_and_true_signals(env_id: str) -> None:
    ideal = gym.make(env_id)
    obs, info = ideal.reset(seed=0)
    assert np.array_equal(info["measured"]["y"], info["y"])
    bench = gym.make(env_id, sensors="bench")
    obs_b, info_b = bench.reset(seed=0)
    np.testing.assert_array_equal(info_b["y"], info["y"])  # same truth
    assert not np.array_equal(
        info_b["measured"]["p_a"], info_b["true_state"][[2] if len(info["y"]) == 1 else [4, 7]]
    )
    n = len(info["y"])
    for _ in range(3):
        act = np.zeros(n, np.float32)
        obs_b, _, _, _, info_b = bench.step(act)
    e_meas = info_b["measured"]["y"] - info_b["y_d"]
    from ehagym.envs import layout

    np.testing.assert_allclose(layout.decode(obs_b, n)["e"], e_meas, rtol=1e-5, atol=1e-9)
    # the encoder error is bounded by about one count of cylinder travel
    assert np.all(np.abs(info_b["measured"]["y"] - info_b["y"]) < 1.2e-3)
    # pressure noise of the bench preset: about 0.5 bar
    dp = info_b["measured"]["p_a"] - np.asarray(info_b["true_state"])[[2] if n == 1 else [4, 7]]
    assert np.all(np.abs(dp) < 5 * 5e4) and np.any(dp != 0)
