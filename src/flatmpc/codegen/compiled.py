"""Fly a compiled controller (``flatmpc codegen``) through flatmpc's simulator, by ctypes."""

from __future__ import annotations

import ctypes
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from flatmpc.control.base import Controller, StepInfo
from flatmpc.errors import CodegenError
from flatmpc.planning.trajectory import Trajectory
from flatmpc.codegen.build import find_library
from flatmpc.codegen.generate import EXPORTABLE_MODES, trajectory_digest

__all__ = ["CompiledController", "manifest_mismatches"]


class _Info(ctypes.Structure):
    _fields_ = [("tau", ctypes.c_double), ("tau_c", ctypes.c_double),
                ("path_distance", ctypes.c_double), ("wind", ctypes.c_double * 2),
                ("x_ref", ctypes.c_double * 3), ("u_ref", ctypes.c_double * 2),
                ("cell", ctypes.c_int), ("status", ctypes.c_int), ("iterations", ctypes.c_int),
                ("rebuilds", ctypes.c_int), ("failures", ctypes.c_long),
                ("alpha", ctypes.c_double)]


#: The manifest's identified settings a flight must share: (key, name, what sets it).
_IDENTIFIED = (("turn_gain", "turn gain", "plant"),
               ("response_delay_s", "response delay", "plant and sensors"),
               ("gust_lag_s", "gust lag", "plant"),
               ("gust_filter_s", "gust filter", "sensors"))


def manifest_mismatches(manifest: dict[str, Any], scenario: Any, trajectory: Trajectory,
                        project: str | Path = "the project", plant: Any = None) -> list[str]:
    """How a compiled project's identified settings differ from a flight's.

    A project carries the turn gain, response delay, gust lag and gust filter identified
    for the plant and sensors it was generated for (``flatmpc codegen --plant``); this
    compares them with those :func:`flatmpc.control.identify.identify` finds for ``plant``
    (default ``scenario``'s plant) and the scenario's sensors (e.g. a project made for the 3-DOF plant flown on the 6-DOF one).

    Parameters
    ----------
    manifest : dict
        The project's ``manifest.json`` (:meth:`CompiledController.manifest_of`).
    scenario : Scenario
        The flight's scenario (its plant, sensors and controller settings).
    trajectory : Trajectory
        The flight's reference.
    project : str or Path
        The project's name in the messages.
    plant : Plant, optional
        The vehicle of the flight; default the scenario's own.

    Returns
    -------
    list of str
        One sentence per setting that differs by more than 1e-9; empty when they agree.
    """
    from flatmpc.control.identify import identify
    from flatmpc.sim.runner import make_plant

    ident = identify(scenario, trajectory, make_plant(scenario) if plant is None else plant).controller
    out = []
    for key, name, of in _IDENTIFIED:
        v, made = getattr(ident, key), manifest.get(key)
        if isinstance(v, float) and made is not None and abs(v - float(made)) > 1e-9:
            out.append(f"{project} was generated with the {name} {float(made):g}; for this "
                       f"flight's {of} it is {v:.3g} (generate it for the "
                       f"{scenario.simulation.plant} plant and these sensors)")
    return out


_DOUBLE6 = ctypes.c_double * 6
_DOUBLE2 = ctypes.c_double * 2


class CompiledController(Controller):
    """The C controller of a generated and built project, as a
    :class:`~flatmpc.control.base.Controller`.

    Parameters
    ----------
    project : path
        The directory :func:`~flatmpc.codegen.generate` wrote (built: its
        ``build/libflatmpc_controller.so``).
    trajectory : Trajectory, optional
        The reference the simulator flies; it must be the one the project was generated
        for (checked by its digest).

    Attributes
    ----------
    manifest : dict
        The project's ``manifest.json``.
    info : StepInfo
        As the Python controller's (``solve_s`` is the wall time of the C call).
    record : dict
        ``wind_estimate``, ``x_ref_used``, ``u_ref_used`` and, when re-timed,
        ``path_distance_m``.

    Notes
    -----
    The controller's state is static in its library, so one process flies one compiled
    controller at a time (a second instance of the same library shares the state).
    """

    replans = False

    @staticmethod
    def manifest_of(project: str | Path) -> dict[str, Any]:
        """The ``manifest.json`` of a generated project.

        Raises
        ------
        CodegenError
            If ``project`` is not a generated project.
        """
        p = Path(project)
        mf = p / "manifest.json"
        try:
            m = json.loads(mf.read_text())
        except (OSError, ValueError):
            raise CodegenError(f"--controller: {str(p)!r} is not a project written by "
                               f"`flatmpc codegen` (no readable manifest.json)") from None
        if not isinstance(m, dict) or m.get("mode") not in EXPORTABLE_MODES:
            raise CodegenError(f"--controller: {str(mf)!r} names no exported mode")
        return m

    def __init__(self, project: str | Path, trajectory: Trajectory | None = None) -> None:
        p = Path(project)
        self.manifest: dict[str, Any] = self.manifest_of(p)
        if trajectory is not None and trajectory_digest(trajectory) != self.manifest["trajectory"]:
            raise CodegenError(f"--controller: {str(p)!r} was generated for another reference "
                               f"(scenario {self.manifest['scenario']!r}); generate it again "
                               f"for this scenario")
        self.library_path = find_library(p)
        lib = ctypes.CDLL(str(self.library_path))
        lib.fmpc_init.restype = ctypes.c_int
        lib.fmpc_reset.argtypes = [ctypes.c_double, _DOUBLE6, _DOUBLE2]
        lib.fmpc_step.argtypes = [ctypes.c_double, _DOUBLE6, _DOUBLE2]
        lib.fmpc_step.restype = ctypes.c_int
        lib.fmpc_last_info.restype = ctypes.POINTER(_Info)
        lib.fmpc_mode.restype = ctypes.c_char_p
        self._lib = lib
        self.mode = lib.fmpc_mode().decode()
        self.name = f"{self.mode}-c"
        self.trajectory = trajectory
        if lib.fmpc_init() != 0:
            raise CodegenError(f"--controller: fmpc_init failed in {self.library_path}")
        self._y = _DOUBLE6()
        self._u = _DOUBLE2()
        self._info = lib.fmpc_last_info().contents
        self.info = StepInfo(horizon=int(self.manifest["horizon"]))
        self.record: dict[str, Any] = {}
        self._wind = np.zeros(2)

    @property
    def wind_estimate(self) -> np.ndarray:
        return self._wind

    def carry_wind(self, estimate: np.ndarray) -> None:
        raise CodegenError("a compiled controller cannot take over mid-flight (no replanning)")

    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray) -> None:
        y = np.asarray(y0, float)
        u = np.asarray(u0, float)
        self._y[:] = y[:6].tolist()
        self._u[:] = u[:2].tolist()
        self._lib.fmpc_reset(float(t0), self._y, self._u)
        i = self._info
        self.info = StepInfo(tau=i.tau, tau_c=i.tau_c, horizon=int(self.manifest["horizon"]))

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        self._y[:] = np.asarray(y, float)[:6].tolist()
        t_start = time.perf_counter()
        status = self._lib.fmpc_step(float(t), self._y, self._u)
        solve_s = time.perf_counter() - t_start
        i = self._info
        self._wind = np.array(i.wind[:])
        self.info = StepInfo(tau=i.tau, tau_c=i.tau_c, alpha=i.alpha, cell=i.cell, solve_s=solve_s,
                             status=int(status), horizon=int(self.manifest["horizon"]))
        rec = {"wind_estimate": self._wind, "x_ref_used": np.array(i.x_ref[:]),
               "u_ref_used": np.array(i.u_ref[:])}
        if np.isfinite(i.path_distance):
            rec["path_distance_m"] = float(i.path_distance)
        self.record = rec
        return np.array(self._u[:])

    @property
    def failures(self) -> int:
        """Steps without a usable QP solution so far."""
        return int(self._info.failures)
