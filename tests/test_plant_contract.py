"""A plant of the user's own, defined here outside the package, flown through the public API.

The plant is the coordinated turn (8.35) whose bank follows its command through a
first-order lag, as an autopilot's roll loop does. It implements only the documented
contract (:class:`flatmpc.Plant`). Identification must find its lag, every MPC mode must
fly it, and the identified controller must fly it better than one identified on another
plant (which flatmpc warns about).
"""

from __future__ import annotations

import numpy as np
import pytest

import flatmpc as fm

#: The plant's bank lag [s].
TAU_BANK = 0.25
#: Identification's delay is a multiple of Te; a first-order lag reads as its time constant.
TOL_DELAY_S = 0.03
#: Bound on the path error of a flight of this short mission under 5 m/s of crosswind [m].
PATH_RMS_TOL_M = 0.5


class LaggedBankPlant(fm.Plant):
    """(8.35) with ``Φ̇ = (Φ_c − Φ) / τ``: only the methods the contract asks for."""

    name = "lagged-bank"

    def __init__(self, tau: float = TAU_BANK, wind: fm.Wind = fm.Wind()) -> None:
        self.tau = tau
        self.wind = wind
        self.model = fm.UAV3DOF()

    def reset(self, position, heading, airspeed):
        self.x = np.array([position[0], position[1], heading], float)
        self.h = float(position[2])
        self.va, self.phi = float(airspeed), 0.0
        self.t, self.status = 0.0, "ok"

    def step(self, u_cmd, dt):
        n = 4
        h = dt / n
        for _ in range(n):
            self.phi += h / self.tau * (float(u_cmd[1]) - self.phi)
            self.va = float(u_cmd[0])
            self.x = self.x + h * self.model.dynamics(self.x, np.array([self.va, self.phi]),
                                                      self.wind.vector)
        self.t += dt

    def output(self):
        return np.array([self.x[0], self.x[1], self.x[2], self.h, self.va, self.phi])

    def set_wind(self, wind):
        self.wind = wind


@pytest.fixture(scope="module")
def case():
    sc = fm.Scenario("contract", fm.Mission([0.0, 0.0, 150.0],
                                            [[700.0, 0.0], [1100.0, 500.0], [1100.0, 1100.0]]),
                     simulation=fm.SimulationSettings(wind=fm.Wind(0.0, -5.0)))
    return sc, fm.plan_scenario(sc)


def test_identification_finds_the_plants_lag(case):
    sc, traj = case
    plant = LaggedBankPlant()
    ident = fm.identify(sc, traj, plant).controller
    assert ident.response_delay_s == pytest.approx(TAU_BANK, abs=TOL_DELAY_S)
    assert ident.turn_gain == pytest.approx(1.0, abs=0.01)
    assert ident.gust_lag_s == 0.0
    # the plant it was given is untouched: identification flew its calm copy
    assert plant.wind == fm.Wind()
    assert not hasattr(plant, "x")


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["tracking", "path", "speed", "speed-linear"])
def test_every_mpc_mode_flies_the_users_plant(case, mode):
    sc, traj = case
    plant = LaggedBankPlant()
    res, m = fm.run_case(sc, traj, mode, plant=plant)
    assert m.completed, m
    assert m.path_error_rms_m < PATH_RMS_TOL_M, m
    assert plant.wind == sc.simulation.wind          # run_case flew the scenario's wind
    assert res.meta["plant"] == "lagged-bank"


@pytest.mark.slow
def test_the_controller_identified_on_the_plant_flies_it_better(case):
    sc, traj = case
    plant = LaggedBankPlant(wind=sc.simulation.wind)
    Te = sc.controller.Te
    ctrl = fm.make_controller("path", sc, traj, plant=plant)
    assert ctrl.response_delay == pytest.approx(TAU_BANK, abs=TOL_DELAY_S)
    good = fm.compute_metrics(fm.simulate(traj, ctrl, plant, Te), traj, sc.limits)
    other = fm.make_controller("path", sc, traj)          # identified on the 3-DOF plant
    with pytest.warns(fm.IdentificationWarning, match="identified on 3dof"):
        res = fm.simulate(traj, other, plant, Te)
    bad = fm.compute_metrics(res, traj, sc.limits)
    assert good.completed and bad.completed
    assert good.path_error_rms_m < 0.8 * bad.path_error_rms_m, (good, bad)


def test_a_controller_left_to_identify_says_so(case):
    sc, traj = case
    with pytest.warns(fm.IdentificationWarning, match="no plant was identified"):
        fm.PathMPC(traj, sc.limits, sc.controller)
