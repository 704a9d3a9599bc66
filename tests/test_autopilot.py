"""Autopilot of the 6-DOF plant: gain design, closed-loop stability, step responses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatmpc.sim.autopilot import AutopilotDesign, AutopilotGains
from flatmpc.errors import ScenarioError
from flatmpc.sim.fixedwing import FixedWingPlant
from flatmpc.models.fixedwing import AEROSONDE, transfer_functions, trim

DT = 0.01
H0 = 100.0


def _fly(plant, u, seconds):
    ys, ds = [], []
    for _ in range(int(round(seconds / DT))):
        plant.step(np.asarray(u, float), DT)
        ys.append(plant.output())
        ds.append(plant.delta)
    return np.array(ys), np.array(ds)


def _settling_time(t, y, target, band):
    outside = np.nonzero(np.abs(y - target) > band)[0]
    return 0.0 if outside.size == 0 else t[outside[-1]]


def test_gains_place_the_design_poles():
    t = trim(25.0)
    tf = transfer_functions(t)
    d = AutopilotDesign()
    g = AutopilotGains.from_trim(AEROSONDE, t, d)
    # roll: s² + (a_φ1 + a_φ2 kd) s + a_φ2 kp = s² + 2ζω s + ω²
    assert tf.a_phi2 * g.kp_phi == pytest.approx(d.omega_phi**2)
    assert tf.a_phi1 + tf.a_phi2 * g.kd_phi == pytest.approx(2 * d.zeta_phi * d.omega_phi)
    # pitch: s² + (a_θ1 + a_θ3 kd) s + (a_θ2 + a_θ3 kp)
    assert tf.a_theta2 + tf.a_theta3 * g.kp_theta == pytest.approx(d.omega_theta**2)
    assert tf.a_theta1 + tf.a_theta3 * g.kd_theta == pytest.approx(2 * d.zeta_theta
                                                                  * d.omega_theta)
    assert 0.5 < g.k_theta_dc < 1.0
    assert g.kp_V > 0 and g.ki_V > 0 and g.kp_h > 0 and g.ki_h > 0
    with pytest.raises(ScenarioError, match="omega_phi"):
        AutopilotDesign(omega_phi=-1.0)


@pytest.mark.parametrize("inner_dt", [0.005, 0.01])
def test_discrete_closed_loop_is_stable_at_trim(inner_dt):
    """Jacobian of one inner sample (plant + autopilot states) has spectral radius < 1."""
    plant = FixedWingPlant(inner_dt=inner_dt)
    plant.reset([0.0, 0.0, H0], 0.0, 25.0)
    ap = plant.autopilot
    x0 = list(plant._x)
    idx = [2, 3, 4, 5, 6, 7, 9, 10, 11]          # pn, pe, ψ are neutral without wind

    def step_map(z):
        x = list(x0)
        for i, k in enumerate(idx):
            x[k] = z[i]
        ap.int_h, ap.int_V, ap.xi_r = z[9:]
        plant._x, plant._va, plant.status = x, plant._airspeed(x), "ok"
        plant.step(np.array([25.0, 0.0]), inner_dt)
        return np.array([plant._x[k] for k in idx] + [ap.int_h, ap.int_V, ap.xi_r])

    z0 = np.array([x0[k] for k in idx] + [0.0, 0.0, 0.0])
    np.testing.assert_allclose(step_map(z0), z0, atol=1e-12)     # trim is a fixed point
    J = np.empty((12, 12))
    for j in range(12):
        e = np.zeros(12)
        e[j] = 1e-6 * max(1.0, abs(z0[j]))
        J[:, j] = (step_map(z0 + e) - step_map(z0 - e)) / (2 * e[j])
    rho = np.abs(np.linalg.eigvals(J)).max()
    assert rho < 1.0 - 0.2 * inner_dt            # every mode decays faster than e^{-0.2 t}


def test_bank_step_settles_with_bounded_overshoot():
    plant = FixedWingPlant()
    plant.reset([0.0, 0.0, H0], 0.0, 25.0)
    y, d = _fly(plant, [25.0, 0.3], 3.0)
    t = np.arange(1, len(y) + 1) * DT
    phi = y[:, 5]
    assert phi.max() < 0.3 * 1.25
    assert _settling_time(t, phi, 0.3, 0.02 * 0.3) < 3.0
    assert np.abs(d[:, :3]).max() <= AEROSONDE.surface_limit
    assert np.abs(y[:, 3] - H0).max() < 1.0


def test_airspeed_step_settles_and_throttle_stays_in_range():
    plant = FixedWingPlant()
    plant.reset([0.0, 0.0, H0], 0.0, 25.0)
    y, d = _fly(plant, [22.0, 0.0], 10.0)
    t = np.arange(1, len(y) + 1) * DT
    va = y[:, 4]
    assert va.min() > 22.0 - 0.25 * 3.0
    assert _settling_time(t, va, 22.0, 0.1) < 6.0
    assert d[:, 3].min() >= 0.0 and d[:, 3].max() <= 1.0
    assert d[:, 3].min() == 0.0                   # it did saturate (anti-windup exercised)
    assert np.abs(y[:, 3] - H0).max() < 2.0


def test_altitude_held_through_full_turn():
    plant = FixedWingPlant()
    plant.reset([0.0, 0.0, H0], 0.0, 25.0)
    y, _ = _fly(plant, [25.0, 0.43], 38.0)
    assert y[-1, 2] > 2 * math.pi
    assert np.abs(y[:, 3] - H0).max() < 3.0
    assert np.abs(y[:, 4] - 25.0).max() < 0.5
