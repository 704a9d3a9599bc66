"""The 6-DOF fixed-wing model (Aerosonde) and the FixedWingPlant built on it.

References are hand-computed numbers from the formulas, independent re-computations
(rotation matrices from scipy, propeller speed from ``np.roots``), finite differences
of the model, and simulate-and-compare checks of the plant frames.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flatmpc.errors import ScenarioError
from flatmpc.sim.fixedwing import FixedWingPlant
from flatmpc.models.fixedwing import (AEROSONDE, FixedWingParams, derivatives, forces_moments,
                                      transfer_functions, trim)
from flatmpc.sim.plant import Plant
from flatmpc.settings.wind import Wind

P = AEROSONDE
EXACT = 1e-12       # float round-off
TIGHT = 1e-9        # independent re-computation of the same formula
FD = 1e-5           # central finite differences
DT = 0.01           # control period of the MPC


def _state(va=0.0, alpha=0.0, beta=0.0, phi=0.0, theta=0.0, psi=0.0, pqr=(0.0, 0.0, 0.0)):
    cb = math.cos(beta)
    return np.array([1.0, 2.0, -100.0, va * math.cos(alpha) * cb, va * math.sin(beta),
                     va * math.sin(alpha) * cb, phi, theta, psi, *pqr])


def _omega(va, dt):
    """Propeller speed: the positive root of a Ω² + b Ω + c = 0 (facts file)."""
    d, rho = P.D_prop, P.rho
    a = rho * d**5 * P.C_Q0 / (2 * math.pi) ** 2
    b = rho * d**4 * P.C_Q1 * va / (2 * math.pi) + P.K_Q * P.K_V / P.R_motor
    c = rho * d**3 * P.C_Q2 * va**2 - P.K_Q * P.V_max * dt / P.R_motor + P.K_Q * P.i0
    roots = np.roots([a, b, c])
    return float(max(roots.real))


def _thrust_torque(va, dt):
    om, d, rho = _omega(va, dt), P.D_prop, P.rho
    t = (rho * d**4 * P.C_T0 * om**2 / (4 * math.pi**2) + rho * d**3 * P.C_T1 * va * om
         / (2 * math.pi) + rho * d**2 * P.C_T2 * va**2)
    q = (rho * d**5 * P.C_Q0 * om**2 / (4 * math.pi**2) + rho * d**4 * P.C_Q1 * va * om
         / (2 * math.pi) + rho * d**3 * P.C_Q2 * va**2)
    return t, q


# --------------------------------------------------------------------------- forces and moments
def test_zero_airspeed_only_gravity():
    phi, theta = 0.3, 0.2
    x = _state(phi=phi, theta=theta)
    fm, air = forces_moments(x, [0.1, -0.1, 0.05, 0.0])
    g = P.g
    expect = P.mass * g * np.array([-math.sin(theta), math.cos(theta) * math.sin(phi),
                                    math.cos(theta) * math.cos(phi)])
    np.testing.assert_allclose(fm[:3], expect, atol=EXACT)
    np.testing.assert_allclose(fm[3:], 0.0, atol=EXACT)
    np.testing.assert_allclose(air, 0.0, atol=EXACT)
    xd = derivatives(x, [0.1, -0.1, 0.05, 0.0])
    np.testing.assert_allclose(xd[3:6], expect / P.mass, atol=EXACT)
    np.testing.assert_allclose(xd[np.r_[0:3, 6:12]], 0.0, atol=EXACT)


def test_lift_and_drag_by_hand():
    # α = 0.1 rad, Va = 20 m/s, level attitude, no rates, surfaces neutral, throttle 0.
    va, alpha = 20.0, 0.1
    qbar_s = 0.5 * 1.2682 * 20.0**2 * 0.55          # 139.502 N
    cl_lin = 0.23 + 5.61 * 0.1                      # 0.791 (sigmoid weight ~1e-8 here)
    lift = qbar_s * cl_lin                          # 110.346 N
    drag = qbar_s * cl_lin**2 / (math.pi * 0.9 * 2.8956**2 / 0.55)   # 2.025 N
    assert lift == pytest.approx(110.346, abs=1e-3)
    assert drag == pytest.approx(2.0250, abs=1e-3)
    thrust, torque = _thrust_torque(va, 0.0)
    fm, air = forces_moments(_state(va, alpha), [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(air, [va, alpha, 0.0], atol=EXACT)
    ca, sa = math.cos(alpha), math.sin(alpha)
    # the sigmoid weight e^{-M (α0 - α)} ≈ 1e-8 moves the lift by ~1e-6 N
    assert fm[0] == pytest.approx(thrust - ca * drag + sa * lift, abs=1e-5)
    assert fm[2] == pytest.approx(P.mass * P.g - sa * drag - ca * lift, abs=1e-5)
    assert fm[1] == pytest.approx(0.0, abs=EXACT)
    # roll moment is the propeller torque with a minus sign; pitch from C_m0 + C_mα α
    assert fm[3] == pytest.approx(-torque, rel=TIGHT)
    assert fm[4] == pytest.approx(qbar_s * 0.18994 * (0.0135 - 2.74 * alpha), rel=TIGHT)


def test_stall_blending_reaches_flat_plate():
    # far beyond α0 the lift coefficient is the flat plate 2 sign(α) sin²α cos α
    va, alpha = 15.0, 0.9
    fm_a, _ = forces_moments(_state(va, alpha), [0.0, 0.0, 0.0, 0.0])
    qbar_s = 0.5 * P.rho * va**2 * P.S_wing
    cl_lin = P.C_L_0 + P.C_L_alpha * alpha
    drag = qbar_s * cl_lin**2 / (math.pi * P.e * P.aspect_ratio)
    lift = qbar_s * 2 * math.sin(alpha) ** 2 * math.cos(alpha)
    thrust, _ = _thrust_torque(va, 0.0)
    expect_fz = P.mass * P.g - math.sin(alpha) * drag - math.cos(alpha) * lift
    assert fm_a[2] == pytest.approx(expect_fz, rel=1e-6)
    assert fm_a[0] == pytest.approx(thrust - math.cos(alpha) * drag + math.sin(alpha) * lift,
                                    rel=1e-6)


def test_static_thrust_and_prop_torque_sign():
    thrust, torque = _thrust_torque(0.0, 0.8)
    fm, _ = forces_moments(_state(), [0.0, 0.0, 0.0, 0.8])
    assert thrust > 0 and torque > 0
    assert fm[0] == pytest.approx(thrust, rel=TIGHT)
    assert fm[3] == pytest.approx(-torque, rel=TIGHT)


def test_position_kinematics_match_scipy_rotation():
    rng = np.random.default_rng(4)
    for _ in range(5):
        phi, theta, psi = rng.uniform(-1.0, 1.0, 3)
        x = _state(va=22.0, alpha=0.1, beta=0.05, phi=phi, theta=theta, psi=psi,
                   pqr=tuple(rng.uniform(-0.5, 0.5, 3)))
        xd = derivatives(x, [0.0, 0.0, 0.0, 0.5])
        R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
        np.testing.assert_allclose(xd[:3], R @ x[3:6], atol=TIGHT)


def test_wind_and_gust_enter_as_relative_velocity():
    rng = np.random.default_rng(5)
    phi, theta, psi = 0.4, 0.15, 2.0
    x = _state(va=25.0, alpha=0.05, phi=phi, theta=theta, psi=psi, pqr=(0.1, -0.05, 0.2))
    wind = np.array([3.0, -4.0, 0.5])
    gust = rng.normal(size=3)
    R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    shifted = x.copy()
    shifted[3:6] = x[3:6] - R.T @ wind - gust
    delta = [-0.1, 0.02, 0.01, 0.6]
    fm_w, air_w = forces_moments(x, delta, wind, gust)
    fm_0, air_0 = forces_moments(shifted, delta)
    np.testing.assert_allclose(fm_w, fm_0, rtol=TIGHT, atol=TIGHT)
    np.testing.assert_allclose(air_w, air_0, rtol=TIGHT, atol=TIGHT)


def test_bad_inputs_raise_scenario_error():
    with pytest.raises(ScenarioError, match="x"):
        derivatives(np.zeros(11), np.zeros(4))
    with pytest.raises(ScenarioError, match="delta"):
        forces_moments(np.zeros(12), np.zeros(3))
    with pytest.raises(ScenarioError, match="mass"):
        FixedWingParams(mass=-1.0)
    with pytest.raises(ScenarioError, match="Jxz"):
        FixedWingParams(Jxz=2.0)
    with pytest.raises(ScenarioError, match="airspeed"):
        trim(-3.0)
    with pytest.raises(ScenarioError, match="throttle"):
        trim(60.0)


# --------------------------------------------------------------------------- trim
def test_trim_matches_published_aerosonde():
    t = trim(25.0)
    assert t.residual < 1e-8
    assert t.alpha == pytest.approx(0.05, abs=0.002)
    assert t.theta == t.alpha
    assert 0.6 < t.throttle < 0.7
    assert t.elevator == pytest.approx(-0.125, abs=0.005)
    assert abs(t.beta) < 1e-3 and abs(t.aileron) < 0.01 and abs(t.rudder) < 0.01
    x = t.state(10.0, 20.0, 100.0, 1.0)
    assert np.linalg.norm(x[3:6]) == pytest.approx(25.0, rel=EXACT)
    xd = derivatives(x, t.delta)
    assert np.abs(xd[3:]).max() < 1e-8
    np.testing.assert_allclose(xd[2], 0.0, atol=1e-9)      # level


def test_trim_at_other_airspeed_and_airframe():
    heavy = dataclasses.replace(AEROSONDE, mass=13.0)
    t, th = trim(18.0), trim(18.0, heavy)
    assert t.residual < 1e-8 and th.residual < 1e-8
    assert th.alpha > t.alpha > trim(25.0).alpha


def test_transfer_functions_match_finite_differences():
    t = trim(25.0)
    tf = transfer_functions(t)
    x0, d0 = t.state(), t.delta

    def dxd(i_state=None, i_delta=None, h=1e-6):
        xp, xm, dp, dm = x0.copy(), x0.copy(), d0.copy(), d0.copy()
        if i_state is not None:
            xp[i_state] += h
            xm[i_state] -= h
        else:
            dp[i_delta] += h
            dm[i_delta] -= h
        return (derivatives(xp, dp) - derivatives(xm, dm)) / (2 * h)

    assert dxd(i_delta=1)[9] == pytest.approx(tf.a_phi2, rel=FD)       # ∂ṗ/∂δa
    assert -dxd(i_state=9)[9] == pytest.approx(tf.a_phi1, rel=FD)      # −∂ṗ/∂p
    assert dxd(i_delta=0)[10] == pytest.approx(tf.a_theta3, rel=FD)    # ∂q̇/∂δe
    assert -dxd(i_state=10)[10] == pytest.approx(tf.a_theta1, rel=FD)  # −∂q̇/∂q
    assert dxd(i_delta=3)[3] == pytest.approx(tf.a_V2, rel=FD)         # ∂u̇/∂δt
    assert tf.a_phi1 > 0 and tf.a_phi2 > 0 and tf.a_theta2 > 0 and tf.a_theta3 < 0
    assert tf.a_V1 > 0 and tf.a_V2 > 0


# --------------------------------------------------------------------------- plant
def _fly(plant, u, seconds):
    out = []
    for _ in range(int(round(seconds / DT))):
        plant.step(np.asarray(u, float), DT)
        out.append(plant.output())
    return np.array(out)


def test_plant_is_a_plant_and_starts_at_trim():
    plant = FixedWingPlant(wind=Wind(3.0, -4.0), gusts="moderate", seed=2)
    assert isinstance(plant, Plant) and plant.name == "6dof"
    plant.reset(np.array([10.0, -20.0, 150.0]), 0.7, 25.0)
    y = plant.output()
    np.testing.assert_allclose(y, [10.0, -20.0, 0.7, 150.0, 25.0, 0.0], atol=1e-9)
    assert plant.status == "ok" and plant.t == 0.0


@pytest.mark.parametrize("heading, direction", [(0.0, (1.0, 0.0)), (math.pi / 2, (0.0, 1.0)),
                                                (math.pi, (-1.0, 0.0))])
def test_plant_flies_along_its_heading(heading, direction):
    plant = FixedWingPlant()
    plant.reset([0.0, 0.0, 100.0], heading, 25.0)
    y = _fly(plant, [25.0, 0.0], 2.0)[-1]
    np.testing.assert_allclose(y[:2], 50.0 * np.array(direction), atol=0.05)
    assert y[2] == pytest.approx(heading, abs=1e-6)
    assert y[3] == pytest.approx(100.0, abs=0.01)


def test_positive_bank_turns_right_and_heading_is_unwrapped():
    plant = FixedWingPlant()
    plant.reset([0.0, 0.0, 100.0], 0.0, 25.0)
    y = _fly(plant, [25.0, 0.43], 40.0)
    assert np.all(np.diff(y[50:, 2]) > 0)            # heading increases: right turn
    assert y[-1, 2] > 2 * math.pi                     # continuous past 360°
    # steady turn rate within 8 % of the coordinated-turn model g tanΦ / v_a
    # (the 6-DOF turns with ~0.6° sideslip from yaw damping: a few % slower)
    rate = np.polyfit(np.arange(1000, 4000) * DT, y[1000:, 2], 1)[0]
    assert rate == pytest.approx(P.g * math.tan(0.43) / 25.0, rel=0.08)


def test_steady_wind_from_east_drifts_west():
    plant = FixedWingPlant(wind=Wind(0.0, -5.0))
    plant.reset([0.0, 0.0, 100.0], 0.0, 25.0)
    y = _fly(plant, [25.0, 0.0], 10.0)[-1]
    assert y[1] == pytest.approx(-50.0, abs=0.5)      # 5 m/s west for 10 s
    assert y[0] == pytest.approx(250.0, abs=0.5)
    assert y[4] == pytest.approx(25.0, abs=1e-3)      # air-relative airspeed


def test_commands_saturate_at_plant_limits():
    plant = FixedWingPlant(airspeed=(20.0, 30.0), bank=0.5)
    plant.reset([0.0, 0.0, 100.0], 0.0, 25.0)
    plant.step(np.array([50.0, -1.2]), DT)
    np.testing.assert_allclose(plant.u, [30.0, -0.5])


def test_gusty_flight_is_seeded_and_stays_in_envelope():
    runs = []
    for seed in (7, 7, 8):
        plant = FixedWingPlant(gusts="moderate", seed=seed, wind=Wind.from_meteo(5.0, 1.0))
        plant.reset([0.0, 0.0, 80.0], 0.0, 25.0)
        runs.append(_fly(plant, [25.0, 0.2], 10.0))
        assert plant.status == "ok"
        assert np.abs(runs[-1][:, 3] - 80.0).max() < 5.0
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0] - runs[2]).max() > 0.1


def test_envelope_stops_the_run():
    plant = FixedWingPlant(min_airspeed=24.0)
    plant.reset([0.0, 0.0, 100.0], 0.0, 25.0)
    _fly(plant, [15.0, 0.0], 5.0)
    assert plant.status.startswith("stall")
    frozen, t = plant.output(), plant.t
    plant.step(np.array([25.0, 0.0]), DT)
    np.testing.assert_array_equal(plant.output(), frozen)
    assert plant.t == t


def test_plant_bad_input_raises():
    with pytest.raises(ScenarioError, match="gusts"):
        FixedWingPlant(gusts="severe")
    with pytest.raises(ScenarioError, match="airspeed"):
        FixedWingPlant(airspeed=(30.0, 20.0))
    plant = FixedWingPlant()
    with pytest.raises(ScenarioError, match="reset"):
        plant.step(np.array([25.0, 0.0]), DT)
    with pytest.raises(ScenarioError, match="position"):
        plant.reset([0.0, 0.0], 0.0, 25.0)
    with pytest.raises(ScenarioError, match="airspeed"):
        plant.reset([0.0, 0.0, 100.0], 0.0, 80.0)
    plant.reset([0.0, 0.0, 100.0], 0.0, 25.0)
    with pytest.raises(ScenarioError, match="dt"):
        plant.step(np.array([25.0, 0.0]), 0.0)


@pytest.mark.parametrize("va", [18.0, 20.5, 22.0, 24.58, 25.0, 27.3, 30.0])
def test_trim_over_the_flight_envelope(va):
    """Trim must succeed at every airspeed the planner may choose (regression: 24.58 m/s
    was rejected although the residual was 4e-15)."""
    tr = trim(va)
    assert tr.residual < 1e-8 and 0.0 <= tr.throttle <= 1.0


def test_set_wind_is_a_step_gust_for_both_plants_and_the_faults_wrapper():
    """``Plant.set_wind``: the 3-DOF plant drifts with the new wind from the next step on;
    the 6-DOF vehicle keeps its ground velocity and meets it as a gust (its nose turns
    into the new relative wind); the sensor-faults wrapper passes it on; a later reset
    starts in it; anything but a Wind is refused by name."""
    from flatmpc.sim.sensors import SensorFaults
    from flatmpc.sim.plant import UAV3DOFPlant

    p3 = UAV3DOFPlant()
    p3.reset(np.array([0.0, 0.0, 150.0]), 0.0, 23.0)
    p3.set_wind(Wind(0.0, 2.0))
    p3.step(np.array([23.0, 0.0]), 0.1)
    assert p3.output()[1] == pytest.approx(0.2)
    p6 = FixedWingPlant()
    wrapped = SensorFaults(p6, delay_steps=1)
    wrapped.reset(np.array([0.0, 0.0, 150.0]), 0.0, 23.0)
    wrapped.set_wind(Wind(0.0, 2.0))
    assert p6.wind == Wind(0.0, 2.0)
    for _ in range(100):
        p6.step(np.array([23.0, 0.0]), DT)
    assert p6.output()[2] < -0.03               # turned into the wind from the west
    p6.reset(np.array([0.0, 0.0, 150.0]), 0.0, 23.0)
    y0 = p6.output()
    p6.step(np.array([23.0, 0.0]), DT)
    assert (p6.output()[1] - y0[1]) / DT == pytest.approx(2.0, abs=0.05)
    for plant in (p3, p6, wrapped):
        with pytest.raises(ScenarioError, match="wind"):
            plant.set_wind((0.0, 2.0))
