"""Two-link arm, triangle mounts, coupled plant, feasibility."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import oracle
import pytest
from scipy.integrate import solve_ivp

from ehagym.physics import arm as A
from ehagym.physics import arm_kernels
from ehagym.physics import coupled as C
from ehagym.physics.integrate import DEFAULT_SUBSTEP, n_substeps
from ehagym.physics.params import EHAParams, ParameterError
from ehagym.scenario.feasibility import feasibility_report, load_pressure, paper_reference

P = C.ArmPlantParams()
ARM = P.arm
BAR = 1e5


def _random_state(rng: np.random.Generator, n: int) -> np.ndarray:
    """States inside the working range: cylinders within +-29 mm, pressures in [p_r, p_s]."""
    y = rng.uniform(-0.029, 0.029, (n, 2))
    yd = rng.uniform(-0.2, 0.2, (n, 2))
    p_a = rng.uniform(3e5, 39e5, (n, 2))
    p_b = rng.uniform(3e5, 39e5, (n, 2))
    x_v = rng.uniform(-1e-3, 1e-3, (n, 2))
    return C.state_from_cylinder(y, yd, p_a, p_b, x_v, P)


# ---- arm alone -------------------------------------------------------------------------------
def test_energy_conserved_without_damping_10s():
    """Unforced, undamped arm (heavy pistons to exercise the reflected-mass terms): tiny drift."""
    m_rod = (2.0, 1.0)
    x = np.array([ARM.shoulder.q_mid, ARM.elbow.q_mid, 1.0, -1.5])
    e0 = float(A.energy(x[:2], x[2:], ARM, m_rod))
    h = 1e-3
    drift = 0.0
    span = 0.0
    for _ in range(10_000):
        x = oracle.rk4_step(A.arm_derivative, x, h, np.zeros(2), ARM, m_rod)
        e = float(A.energy(x[:2], x[2:], ARM, m_rod))
        drift = max(drift, abs(e - e0))
        span = max(span, float(0.5 * x[2:] @ A.mass_matrix(x[:2], ARM, m_rod) @ x[2:]))
    assert span > 1.0  # the arm really swings (kinetic energy of joules)
    assert drift < 1e-6  # J, over 10 s


def test_forward_inverse_dynamics_consistent():
    rng = np.random.default_rng(1)
    q, qd, qdd = rng.normal(size=(3, 50, 2))
    m_rod = (0.15, 0.3)
    tau = A.inverse_dynamics(q, qd, qdd, ARM, m_rod)
    np.testing.assert_allclose(A.forward_dynamics(q, qd, tau, ARM, m_rod), qdd, rtol=1e-10, atol=1e-10)
    m = A.mass_matrix(q, ARM, m_rod)
    assert np.all(np.linalg.eigvalsh(m) > 0.0)


def test_energy_rate_equals_power_of_forces():
    """dE/dt along the coupled derivative equals the cylinder power F y' plus the tip-force power."""
    rng = np.random.default_rng(2)
    x = _random_state(rng, 20)
    f_tip = rng.normal(scale=20.0, size=(20, 2))
    dx = C.derivative(x, np.zeros((20, 2)), f_tip, P)
    eps = 1e-6
    q, qd = x[:, :2], x[:, 2:4]
    de = (A.energy(q + eps * dx[:, :2], qd + eps * dx[:, 2:4], ARM, P.m_rod)
          - A.energy(q - eps * dx[:, :2], qd - eps * dx[:, 2:4], ARM, P.m_rod)) / (2 * eps)
    _, yd = C.cylinder_kinematics(x, P)
    v_tip = np.einsum("nij,nj->ni", A.tip_jacobian(q, ARM), qd)
    power = (C.cylinder_forces(x, P) * yd).sum(-1) + (f_tip * v_tip).sum(-1)
    np.testing.assert_allclose(de, power, rtol=1e-6, atol=1e-6)


# ---- mounts ----------------------------------------------------------------------------------
@pytest.mark.parametrize("mount", [ARM.shoulder, ARM.elbow], ids=["shoulder", "elbow"])
def test_virtual_work_lever_matches_finite_difference(mount):
    q = mount.q_mid + np.linspace(-0.6, 0.6, 41)
    h = 1e-6
    fd1 = (A.mount_length(q + h, mount) - A.mount_length(q - h, mount)) / (2 * h)
    fd2 = (A.mount_lever(q + h, mount) - A.mount_lever(q - h, mount)) / (2 * h)
    np.testing.assert_allclose(A.mount_lever(q, mount), fd1, rtol=1e-8)
    np.testing.assert_allclose(A.mount_curvature(q, mount), fd2, rtol=1e-6, atol=1e-9)
    # virtual work: a force F on the rod does F dL = tau dq
    force = 700.0
    tau = force * A.mount_lever(q, mount)
    work = force * (A.mount_length(q + h, mount) - A.mount_length(q - h, mount))
    np.testing.assert_allclose(tau * 2 * h, work, rtol=1e-8)


def test_paper_mount_numbers():
    """The paper's a_1, b_1: 1.4 deg of joint is ~1.1 mm of cylinder travel, arm ~45 mm at mid-stroke."""
    m = ARM.shoulder
    assert (m.a, m.b) == (0.322, 0.045)
    d = math.sqrt(m.a**2 + m.b**2 + 2 * m.a * m.b * math.sin(math.radians(1.4))) - math.hypot(m.a, m.b)
    assert d == pytest.approx(1.1e-3, abs=0.05e-3)
    assert m.lever_mid == pytest.approx(0.0446, abs=2e-4)
    y, _, _ = A.cylinder_from_joint(m.q_mid + math.radians(1.4), 0.0, 0.0, m)
    assert float(y) == pytest.approx(d, rel=1e-9)


@pytest.mark.parametrize("mount", [ARM.shoulder, ARM.elbow], ids=["shoulder", "elbow"])
def test_mount_maps_round_trip(mount):
    rng = np.random.default_rng(3)
    y = rng.uniform(-0.029, 0.029, 200)
    yd = rng.uniform(-0.3, 0.3, 200)
    ydd = rng.uniform(-5.0, 5.0, 200)
    q, qd, qdd = A.joint_from_cylinder(y, yd, ydd, mount)
    y2, yd2, ydd2 = A.cylinder_from_joint(q, qd, qdd, mount)
    np.testing.assert_allclose(y2, y, atol=1e-13)
    np.testing.assert_allclose(yd2, yd, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(ydd2, ydd, rtol=1e-10, atol=1e-12)
    assert np.all(A.mount_lever(q, mount) > 0.0)  # extending lifts the link
    np.testing.assert_allclose(A.joint_from_cylinder(0.0, 0.0, 0.0, mount)[0], mount.q_mid, atol=1e-14)
    with pytest.raises(ValueError, match="reach"):
        A.joint_from_cylinder(mount.a + mount.b, 0.0, 0.0, mount)


def test_mount_velocity_acceleration_maps_by_differentiation():
    """Along q(t) = q_mid + 0.5 sin(3 t): y', y'' from the maps equal finite differences of y."""
    m = ARM.elbow
    t = np.linspace(0.0, 2.0, 2001)
    h = 1e-5

    def yq(tt: np.ndarray) -> np.ndarray:
        return A.mount_length(m.q_mid + 0.5 * np.sin(3 * tt), m) - m.L_mid

    q = m.q_mid + 0.5 * np.sin(3 * t)
    _, yd, ydd = A.cylinder_from_joint(q, 1.5 * np.cos(3 * t), -4.5 * np.sin(3 * t), m)
    np.testing.assert_allclose(yd, (yq(t + h) - yq(t - h)) / (2 * h), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(ydd, (yq(t + h) - 2 * yq(t) + yq(t - h)) / h**2, rtol=1e-3, atol=1e-5)


def test_gravity_loads_the_cap_side():
    x = C.equilibrium_state(np.zeros(2), P)
    assert np.all(C.required_forces(np.zeros(2), np.zeros(2), np.zeros(2), P) > 0.0)
    for i, act in enumerate(P.actuators):  # the cap side holds the arm up: p_a A_a > p_b A_b
        assert x[4 + 3 * i] * act.A_a > x[5 + 3 * i] * act.A_b


# ---- coupled plant ---------------------------------------------------------------------------
def test_coupled_uses_cylinder_force_times_lever():
    """q'' of the coupled plant equals the arm's forward dynamics with tau = F dL/dq (F.D. lever)."""
    rng = np.random.default_rng(4)
    x = _random_state(rng, 30)
    f_tip = rng.normal(scale=10.0, size=(30, 2))
    dx = C.derivative(x, np.zeros((30, 2)), f_tip, P)
    h = 1e-7
    lev = np.stack([(A.mount_length(x[:, i] + h, m) - A.mount_length(x[:, i] - h, m)) / (2 * h)
                    for i, m in enumerate(ARM.mounts)], axis=-1)
    tau = C.cylinder_forces(x, P) * lev + A.tip_torque(x[:, :2], f_tip, ARM)
    qdd = A.forward_dynamics(x[:, :2], x[:, 2:4], tau, ARM, P.m_rod)
    np.testing.assert_allclose(dx[:, 2:4], qdd, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(dx[:, 0:2], x[:, 2:4])


def test_batched_equals_single():
    rng = np.random.default_rng(5)
    x = _random_state(rng, 8)
    u = rng.uniform(-10, 10, (8, 2))
    f = rng.normal(size=(8, 2))
    batch = C.derivative(x, u, f, P)
    for i in range(8):
        np.testing.assert_array_equal(C.derivative(x[i], u[i], f[i], P), batch[i])
    assert C.derivative(x.reshape(2, 4, 10), u.reshape(2, 4, 2), f.reshape(2, 4, 2), P).shape == (2, 4, 10)


def test_hydraulics_match_single_eha():
    """Pressure and spool rates are eha.derivative's for the same cylinder motion (no copy drift)."""
    from ehagym.physics import eha

    rng = np.random.default_rng(6)
    x = _random_state(rng, 10)
    u = rng.uniform(-3, 3, (10, 2))
    dx = C.derivative(x, u, np.zeros(2), P)
    y, yd = C.cylinder_kinematics(x, P)
    for i, act in enumerate(P.actuators):
        xe = np.stack([y[:, i], yd[:, i], x[:, 4 + 3 * i], x[:, 5 + 3 * i], x[:, 6 + 3 * i]], axis=-1)
        de = eha.derivative(xe, u[:, i], 0.0, act)
        np.testing.assert_allclose(dx[:, 4 + 3 * i: 7 + 3 * i], de[:, 2:5], rtol=1e-12)


def test_equilibrium_state_at_rest_is_static():
    x = C.equilibrium_state(np.array([0.01, -0.015]), P)
    dx = C.derivative(x, np.zeros(2), np.zeros(2), P)
    y, yd = C.cylinder_kinematics(x, P)
    np.testing.assert_allclose(y, [0.01, -0.015], atol=1e-14)
    np.testing.assert_allclose(yd, 0.0, atol=1e-14)
    assert np.all(np.abs(dx[2:4]) < 1e-9)  # rad/s^2
    assert np.all(np.abs(dx[[4, 5, 7, 8]]) < 1.0)  # Pa/s
    # the spool is the standing opening of the hold voltage K_sv u = x_v
    u_hold = x[[6, 9]] / np.array([a.K_sv for a in P.actuators])
    assert np.all(np.abs(C.derivative(x, u_hold, np.zeros(2), P)[[6, 9]]) < 1e-12)
    np.testing.assert_array_equal(C.equilibrium_state(0.0, P), C.equilibrium_state(np.zeros(2), P))
    assert C.equilibrium_state(np.zeros((3, 2)), P, yd=0.01).shape == (3, 10)
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        C.equilibrium_state(np.zeros(3), P)


def test_equilibrium_state_on_reference_gives_reference_acceleration():
    """On the paper's references, the inverse-dynamics state reproduces y'' and keeps dp/dt = 0."""
    t = np.linspace(0.0, 2.0, 41)
    y, yd, ydd = paper_reference(t)
    x = C.equilibrium_state(y, P, yd=yd, ydd=ydd)
    dx = C.derivative(x, np.zeros((41, 2)), np.zeros(2), P)
    for i, m in enumerate(ARM.mounts):
        _, _, qdd = A.joint_from_cylinder(y[:, i], yd[:, i], ydd[:, i], m)
        np.testing.assert_allclose(dx[:, 2 + i], qdd, rtol=1e-8, atol=1e-8)
    assert np.max(np.abs(dx[:, [4, 5, 7, 8]])) < 10.0  # Pa/s: both chambers steady
    x3 = x[:, [4, 7]] - np.array([a.v for a in P.actuators]) * x[:, [5, 8]]
    np.testing.assert_allclose(x3, load_pressure(t, P), rtol=1e-9)


def test_params_validation_and_pickle():
    assert pickle.loads(pickle.dumps(P)) == P
    with pytest.raises(ValueError, match="no load spring"):
        C.ArmPlantParams(upper=EHAParams())
    plant = C.ArmPlantParams.from_eha(EHAParams())
    assert plant.upper.K == 0.0 and plant.upper.m == C.M_ROD
    with pytest.raises(ParameterError, match="unknown key"):
        A.arm_params_from_dict({"l3": 1.0})
    with pytest.raises(ParameterError):
        A.arm_params_from_dict({"l1": -0.1})
    arm = A.arm_params_from_dict({"elbow": {"a": 0.2, "b": 0.045, "q_mid_deg": -45.0}})
    assert arm.elbow.q_mid == pytest.approx(math.radians(-45.0))
    with pytest.raises(ValueError, match="b < a"):
        A.TriangleMount(a=0.04, b=0.045)
    # the elbow at phi_mid = 0 puts the +40 mm end stop on the mount's dead point: refused
    dead = dataclasses.replace(ARM, elbow=dataclasses.replace(ARM.elbow, phi_mid=0.0))
    with pytest.raises(ValueError, match="reach"):
        C.ArmPlantParams(arm=dead)


@pytest.mark.parametrize("i", [0, 1], ids=["shoulder", "elbow"])
def test_whole_stroke_inside_the_mount_reach(i):
    mount, act = ARM.mounts[i], P.actuators[i]
    q, _, _ = A.joint_from_cylinder(np.array([-0.5, 0.5]) * act.stroke, 0.0, 0.0, mount)
    assert np.all(A.mount_lever(q, mount) > 0.25 * mount.lever_mid)  # end stops can push the joint


# ---- feasibility -----------------------------------------------------------------------------
def test_nominal_feasibility_table():
    rep = feasibility_report(P)
    lo, hi = P.upper.x3bar_bounds
    assert lo == pytest.approx(-22.876 * BAR, abs=0.01 * BAR)
    assert hi == pytest.approx(38.756 * BAR, abs=0.01 * BAR)
    assert 20 * BAR <= rep.peak[0] <= 35 * BAR  # shoulder peak
    assert rep.trough[1] >= -21 * BAR  # forearm rod side
    assert rep.peak[0] > rep.peak[1]  # the upper arm is loaded more
    assert np.ptp(rep.x3bar[:, 0]) > np.ptp(rep.x3bar[:, 1])
    assert rep.margin > 3 * BAR and rep.feasible
    # the documented table (docs/arm.md), to 0.05 bar
    np.testing.assert_allclose(rep.trough / BAR, [-8.93, -18.71], atol=0.05)
    np.testing.assert_allclose(rep.peak / BAR, [33.57, 22.67], atol=0.05)


def test_friction_is_part_of_the_load():
    """Raising b shifts x3bar by b y'/A_a exactly; the paper's b = 3000 makes the forearm infeasible."""
    t = np.linspace(0.0, 3.0, 301)
    hb = P.replace(upper=dataclasses.replace(P.upper, b=3000.0), fore=dataclasses.replace(P.fore, b=3000.0))
    _, yd, _ = paper_reference(t)
    np.testing.assert_allclose(load_pressure(t, hb) - load_pressure(t, P), 800.0 * yd / P.upper.A_a,
                               rtol=1e-9, atol=1e-6)
    rep = feasibility_report(hb)
    assert rep.margins[1] < 0.0 and rep.trough[1] < rep.lower[1]
    assert feasibility_report(P.with_payload(2.5)).margins[0] < 0.0  # heavy payload: shoulder


# ---- Radau agreement -------------------------------------------------------------------------
def _radau_agreement(t_end: float, kp: float = 200.0, ki: float = 0.0) -> tuple[float, float, np.ndarray]:
    """PI control of the paper's sines, input held 1 ms: max |RK4 - Radau| in y [m] and pressure [Pa]."""
    dt = 1e-3
    n_sub = n_substeps(dt, DEFAULT_SUBSTEP)
    y0, yd0, ydd0 = paper_reference(0.0)
    x = C.equilibrium_state(y0, P, yd=yd0, ydd=ydd0)
    xr = x.copy()
    atol = np.array([1e-11, 1e-11, 1e-9, 1e-9, 1e-3, 1e-3, 1e-13, 1e-3, 1e-3, 1e-13])
    f0 = np.zeros(2)
    err_y = err_p = 0.0
    integral = np.zeros(2)
    for k in range(int(round(t_end / dt))):
        y, _ = C.cylinder_kinematics(x, P)
        e = paper_reference(k * dt)[0] - y
        u = kp * e + ki * integral
        integral = integral + e * dt
        x = arm_kernels.arm_step(x, u, f0, C.pack_arm(P), dt, n_sub, 0.0)
        sol = solve_ivp(lambda _t, z, u=u: C.derivative(z.T, u, f0, P).T, (0.0, dt), xr,
                        method="Radau", rtol=1e-9, atol=atol, vectorized=True)
        assert sol.success
        xr = sol.y[:, -1]
        dy = C.cylinder_kinematics(x, P)[0] - C.cylinder_kinematics(xr, P)[0]
        err_y = max(err_y, float(np.abs(dy).max()))
        err_p = max(err_p, float(np.abs(x[[4, 5, 7, 8]] - xr[[4, 5, 7, 8]]).max()))
    return err_y, err_p, x


def test_rk4_hold_agrees_with_radau_under_p_control():
    """RK4 at DEFAULT_SUBSTEP vs Radau (rtol 1e-9) on the coupled plant: 1 um, 0.1 bar."""
    err_y, err_p, x = _radau_agreement(0.2)
    assert np.all(np.abs(C.cylinder_kinematics(x, P)[0]) > 1e-3)  # it moved
    assert err_y < 1e-6  # m
    assert err_p < 0.1 * BAR


@pytest.mark.slow
def test_rk4_hold_agrees_with_radau_pi_1s():
    err_y, err_p, _ = _radau_agreement(1.0, kp=200.0, ki=15.0)
    assert err_y < 1e-6
    assert err_p < 0.1 * BAR


def test_feasibility_accepts_scenario_references_and_reports_per_step_margin():
    from ehagym.scenario.feasibility import report_at
    from ehagym.scenario.references import paper_references

    t = np.linspace(0.0, 10.0, 2001)
    a = report_at(t, P)
    b = report_at(t, P, paper_references())
    np.testing.assert_allclose(b.x3bar, a.x3bar, rtol=1e-9, atol=1e-3)
    assert a.margin_t.shape == t.shape and a.margin_t.min() == pytest.approx(a.margin)
    assert np.all(a.margin_t >= a.margin)


def test_load_arm_plant_params_from_yaml(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "eha:\n  m: 3.511\n  K: 1000.0\n  b: 2500.0\n"
        "arm:\n  m_rod: 0.2\n  l2: 0.3\n  elbow: {a: 0.2, b: 0.045, phi_mid_deg: -6.0, q_mid_deg: -40.0}\n"
    )
    plant = C.load_arm_plant_params(cfg)
    assert plant.upper.b == 2500.0 and plant.fore.b == 2500.0
    assert plant.m_rod == (0.2, 0.2) and plant.upper.K == 0.0
    assert plant.arm.l2 == 0.3 and plant.arm.elbow.q_mid == pytest.approx(math.radians(-40.0))
    assert plant.arm.shoulder == ARM.shoulder
    cfg.write_text("arm:\n  elbow: {a: 0.2, bb: 0.045}\n")
    with pytest.raises(ParameterError, match="unknown key"):
        C.load_arm_plant_params(cfg)
    assert C.load_arm_plant_params(tmp_path / "none.yaml") == P


def test_documented_config_sections_equal_the_defaults(tmp_path):
    """docs/arm.md's arm:/randomization: YAML block loads to the dataclass defaults (no drift)."""
    from pathlib import Path

    from ehagym.scenario.randomization import RandomizationConfig, load_randomization_config

    doc = (Path(__file__).resolve().parents[1] / "docs" / "arm.md").read_text()
    cfg = tmp_path / "c.yaml"
    cfg.write_text(doc.split("```yaml\n")[-1].split("```")[0])
    plant = C.load_arm_plant_params(cfg)
    for name in ("l1", "l2", "m1", "m2", "com1", "com2", "gyr1", "gyr2", "m_payload", "r_payload", "gravity"):
        assert getattr(plant.arm, name) == pytest.approx(getattr(ARM, name), rel=1e-6), name
    for got, want in zip(plant.arm.mounts, ARM.mounts, strict=True):
        for name in ("a", "b", "phi_mid", "q_mid"):
            assert getattr(got, name) == pytest.approx(getattr(want, name), abs=1e-12), name
    assert plant.m_rod == P.m_rod
    assert load_randomization_config(cfg) == RandomizationConfig()


def test_paper_config_is_the_documented_plant():
    """The shipped paper config (eha: + arm:) builds the plant whose feasibility table docs/arm.md shows."""
    from ehagym.physics.params import PAPER_CONFIG, load_eha_params
    from ehagym.scenario.randomization import RandomizationConfig, load_randomization_config

    assert PAPER_CONFIG.is_file()
    assert C.load_arm_plant_params() == C.load_arm_plant_params(PAPER_CONFIG) == P
    assert load_randomization_config() == load_randomization_config(PAPER_CONFIG) == RandomizationConfig()
    assert load_eha_params() == EHAParams()
