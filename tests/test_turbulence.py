"""Dryden gusts: stationary RMS (exact and sampled), correlation time, seeding, inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatmpc.errors import ScenarioError
from flatmpc.sim.turbulence import DRYDEN_TABLE, DrydenTurbulence, altitude_band_for

RMS_SAMPLED = 0.15      # long seeded run vs σ
RMS_EXACT = 0.01        # stationary RMS of the discrete process vs σ (ZOH error O(dt V/L))
ROWS = [(band, preset) for band in ("low", "medium") for preset in ("light", "moderate")]


@pytest.mark.parametrize("band, preset", ROWS)
def test_stationary_rms_of_discrete_process_is_sigma(band, preset):
    turb = DrydenTurbulence(preset, band, airspeed=25.0, dt=0.01, seed=0)
    np.testing.assert_allclose(turb.rms(), turb.sigma, rtol=RMS_EXACT)
    c = DRYDEN_TABLE[(band, preset)]
    np.testing.assert_array_equal(turb.sigma, [c.sigma_u, c.sigma_v, c.sigma_w])


@pytest.mark.parametrize("band, preset", [("low", "moderate"), ("medium", "light")])
def test_long_seeded_run_rms_within_15_percent(band, preset):
    dt = 0.05
    turb = DrydenTurbulence(preset, band, airspeed=25.0, dt=dt, seed=11)
    g = turb.sample(200_000)                     # 10,000 s
    rms = np.sqrt(np.mean(g**2, axis=0))
    np.testing.assert_allclose(rms, turb.sigma, rtol=RMS_SAMPLED)
    if band == "low":
        # u gust is first order: autocorrelation e^{-1} at lag L_u / Va0
        lag = int(round(DRYDEN_TABLE[(band, preset)].L_u / 25.0 / dt))
        u = g[:, 0] - g[:, 0].mean()
        rho = np.dot(u[:-lag], u[lag:]) / np.dot(u, u)
        assert rho == pytest.approx(math.exp(-1.0), abs=0.08)


def test_none_preset_is_calm_and_seed_reproduces():
    np.testing.assert_array_equal(DrydenTurbulence("none").sample(10), np.zeros((10, 3)))
    a = DrydenTurbulence("light", "low", 25.0, 0.01, seed=3).sample(50)
    b = DrydenTurbulence("light", "low", 25.0, 0.01, seed=3).sample(50)
    c = DrydenTurbulence("light", "low", 25.0, 0.01, seed=4).sample(50)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.01
    assert DrydenTurbulence("light", "low", 25.0, 0.01).step().shape == (3,)


def test_altitude_band_and_bad_input():
    assert altitude_band_for(50.0) == "low"
    assert altitude_band_for(600.0) == "medium"
    with pytest.raises(ScenarioError, match="preset"):
        DrydenTurbulence("severe")
    with pytest.raises(ScenarioError, match="altitude_band"):
        DrydenTurbulence("light", "high")
    with pytest.raises(ScenarioError, match="dt"):
        DrydenTurbulence("light", "low", 25.0, -0.01)
    with pytest.raises(ScenarioError, match="airspeed"):
        DrydenTurbulence("light", "low", 0.0)
