"""Closed-loop simulation: a controller and a plant, stepped every ``Te`` (Fig. 8.2).

:func:`simulate` places the plant (on the reference start by default), then per control
period reads the measurement, asks the controller for a command, records both, and
advances the plant by ``Te`` under a zero-order hold. It stops when the controller's
virtual time reaches the end of the reference, at ``t_end``, or when the plant leaves
its envelope (``plant.status != "ok"``), keeping the data recorded so far. Pure
computation: no file I/O (see :mod:`flatmpc.formats.results`).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flatmpc.control.base import Controller
from flatmpc.errors import IdentificationWarning, ResultFileError, ScenarioError
from flatmpc.sim.plant import OUTPUT_NAMES, Plant
from flatmpc.planning.trajectory import Trajectory

__all__ = ["MARGIN_FRACTION", "MIN_MARGIN_S", "RESULT_VERSION", "SimResult", "simulate"]

#: Version tag of the serialised result format.
RESULT_VERSION = 1

_ARRAYS = ("t", "y", "u", "x_ref", "u_ref", "tau", "tau_c", "alpha", "cell", "solve_s", "status")


@dataclass(frozen=True, eq=False)
class SimResult:
    """Record of one closed-loop run, one row per controller step.

    Attributes
    ----------
    t : ndarray (n,)
        Time of the step [s].
    y : ndarray (n, 6)
        Measurement ``(x, y, Ψ, h, v_a, Φ)`` the controller saw (m, rad, m/s).
    u : ndarray (n, 2)
        Commanded ``(v_a, Φ)``.
    x_ref : ndarray (n, 3)
        Planned reference state at the step's virtual time ``tau`` (no-wind flat maps).
    u_ref : ndarray (n, 2)
        Planned reference input at ``tau``.
    tau, tau_c, alpha : ndarray (n,)
        Virtual time, closest-point time, speed factor (from ``controller.info``).
    cell : ndarray (n,) of int
        Active Voronoi cell (-1 where none).
    solve_s : ndarray (n,)
        Optimisation wall time [s].
    status : ndarray (n,) of int
        :class:`~flatmpc.control.base.SolverStatus` codes.
    Te : float
        Control period [s].
    end : str
        Why the run stopped: ``"end of reference"``, ``"time limit"`` or the plant status.
    wall_s : float
        Wall time of the whole loop [s].
    meta : dict
        Plain metadata (plant, controller, wind, ...).
    extras : dict of str → ndarray
        Optional per-step series (e.g. ``wind_estimate (n, 2)``).
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    tau: np.ndarray
    tau_c: np.ndarray
    alpha: np.ndarray
    cell: np.ndarray
    solve_s: np.ndarray
    status: np.ndarray
    Te: float
    end: str = "end of reference"
    wall_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of recorded controller steps."""
        return int(self.t.size)

    @property
    def ok(self) -> bool:
        """True when the plant stayed in its envelope (the run was not cut short)."""
        return self.end in ("end of reference", "time limit")

    def to_dict(self) -> dict[str, Any]:
        """Plain arrays and scalars (``meta`` as a JSON-able dict), for :mod:`flatmpc.formats.results`."""
        out: dict[str, Any] = {"format": "flatmpc-result", "version": RESULT_VERSION}
        for k in _ARRAYS:
            out[k] = np.asarray(getattr(self, k))
        out["Te"] = float(self.Te)
        out["end"] = self.end
        out["wall_s"] = float(self.wall_s)
        out["meta"] = dict(self.meta)
        out["extras"] = {k: np.asarray(v) for k, v in self.extras.items()}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimResult:
        """Rebuild from :meth:`to_dict`; raises :class:`ResultFileError` on foreign data."""
        try:
            fmt = str(np.asarray(data["format"]))
            if fmt != "flatmpc-result":
                raise ResultFileError(f"format: expected 'flatmpc-result', got {fmt!r}")
            ver = int(np.asarray(data["version"]))
            if ver != RESULT_VERSION:
                raise ResultFileError(f"version: expected {RESULT_VERSION}, got {ver}")
            kw = {k: np.asarray(data[k]) for k in _ARRAYS}
            n = kw["t"].shape[0]
            shapes = {"y": (n, len(OUTPUT_NAMES)), "u": (n, 2), "x_ref": (n, 3), "u_ref": (n, 2)}
            for k, v in kw.items():
                want = shapes.get(k, (n,))
                if v.shape != want:
                    raise ResultFileError(f"{k}: expected shape {want}, got {v.shape}")
            kw["cell"] = kw["cell"].astype(int)
            kw["status"] = kw["status"].astype(int)
            extras = {k: np.asarray(v) for k, v in dict(data.get("extras", {})).items()}
            return cls(Te=float(np.asarray(data["Te"])), end=str(np.asarray(data["end"])),
                       wall_s=float(np.asarray(data["wall_s"])), meta=dict(data.get("meta", {})),
                       extras=extras, **kw)
        except KeyError as e:
            raise ResultFileError(f"result data: missing field {e.args[0]!r}") from None
        except (TypeError, ValueError) as e:
            if isinstance(e, ResultFileError):
                raise
            raise ResultFileError(f"result data: malformed ({e})") from None


#: The default time allowed past the reference's end: the larger of this [s] ...
MIN_MARGIN_S = 60.0
#: ... and this fraction of the reference's duration (a headwind slows the flight).
MARGIN_FRACTION = 0.5


def simulate(trajectory: Trajectory, controller: Controller, plant: Plant, Te: float,
             t_end: float | None = None, *, margin_s: float | None = None,
             start: np.ndarray | None = None, heading: float | None = None,
             airspeed: float | None = None, meta: dict[str, Any] | None = None) -> SimResult:
    """Run ``controller`` on ``plant`` along ``trajectory`` and record every step.

    Parameters
    ----------
    trajectory : Trajectory
        Reference (its start, heading and airspeed place the plant by default).
    controller : Controller
        Reset here with the first measurement and ``u0 = (airspeed, 0)``. Its ``record``
        (name → array; see :class:`~flatmpc.control.base.Controller`) is stored per step in
        ``SimResult.extras``.
    plant : Plant
        Reset here.
    Te : float
        Control period [s], > 0.
    t_end : float, optional
        Hard time limit; default ``trajectory.tf + margin_s``. The run also ends as soon
        as the controller's virtual time ``info.tau`` reaches ``trajectory.tf``.
    margin_s : float, optional
        Time allowed past the end of the reference when ``t_end`` is not given [s];
        default the larger of :data:`MIN_MARGIN_S` and :data:`MARGIN_FRACTION` of the
        reference's duration.
    start : array_like (3,), optional
        Start ``(x, y, h)``; default the reference start at its altitude.
    heading, airspeed : float, optional
        Initial heading [rad] and airspeed [m/s]; default those of the reference at
        ``t0`` in the plant's steady wind (:attr:`~flatmpc.sim.plant.Plant.wind`, the
        wind-aware flat maps: crabbed into the wind, at the airspeed that keeps the
        planned ground speed), the reference's own where the plant does not say.
    meta : dict, optional
        Extra metadata stored in the result.

    Returns
    -------
    SimResult

    Warns
    -----
    IdentificationWarning
        If the controller was identified on another vehicle than ``plant``.
    """
    from flatmpc.control.modes import plant_label

    on = getattr(controller, "identified_on", None)
    if on is not None and on != plant_label(plant):
        warnings.warn(f"the controller was identified on {on} and flies {plant_label(plant)}: "
                      f"build it with make_controller(..., plant=<this plant>)",
                      IdentificationWarning, stacklevel=2)
    if margin_s is None:
        margin_s = max(MIN_MARGIN_S, MARGIN_FRACTION * (trajectory.tf - trajectory.t0))
    if isinstance(Te, bool) or not isinstance(Te, (int, float)) or not np.isfinite(Te) or Te <= 0:
        raise ScenarioError(f"Te: expected a finite control period > 0 s, got {Te!r}")
    if not np.isfinite(margin_s) or margin_s < 0:
        raise ScenarioError(f"margin_s: expected a finite number >= 0 s, got {margin_s!r}")
    t0, tf = trajectory.t0, trajectory.tf
    t_end_given = t_end
    t_end = tf + margin_s if t_end is None else float(t_end)
    if not np.isfinite(t_end) or t_end <= t0:
        raise ScenarioError(f"t_end: expected a finite time > t0 = {t0}, got {t_end!r}")
    x0, u0 = trajectory.state_input(t0)
    if start is None:
        p = np.array([x0[0, 0], x0[0, 1], trajectory.altitude])
    else:
        p = np.asarray(start, float)
        if p.shape == (2,):
            p = np.append(p, trajectory.altitude)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ScenarioError(f"start: expected finite (x, y, h), got {start!r}")
    wind = getattr(plant, "wind", None)
    if (heading is None or airspeed is None) and wind is not None and wind.speed > 0 \
            and trajectory.system.n_z == 2:
        from flatmpc.control.mpc.discretize import air_relative_reference

        t0a = np.array([t0])
        x0, u0 = air_relative_reference(trajectory.system,
                                        trajectory.flags(t0a, trajectory.system.q),
                                        wind.vector, x0)
    psi0 = float(x0[0, 2]) if heading is None else float(heading)
    va0 = float(u0[0, 0]) if airspeed is None else float(airspeed)
    if not (np.isfinite(psi0) and np.isfinite(va0) and va0 > 0):
        raise ScenarioError(f"heading, airspeed: expected finite values (airspeed > 0), got {psi0}, {va0}")
    plant.reset(p, psi0, va0)
    # a replanning controller (``controller.replans``) may lengthen the flight: its
    # current reference's end then sets the stop, and the buffers grow as needed
    replanning = bool(controller.replans)
    n_max = int(np.floor((t_end - t0) / Te + 1e-9)) + 1
    if replanning:
        n_max *= 2
    T = np.empty(n_max)
    Y = np.empty((n_max, len(OUTPUT_NAMES)))
    U = np.empty((n_max, 2))
    TAU = np.empty(n_max)
    TAUC = np.empty(n_max)
    ALPHA = np.empty(n_max)
    CELL = np.empty(n_max, int)
    SOLVE = np.empty(n_max)
    STATUS = np.empty(n_max, int)
    REF = np.zeros(n_max, int)
    rec: dict[str, np.ndarray] = {}
    end = "time limit"
    wall0 = time.perf_counter()
    y = plant.output()
    controller.reset(t0, y, np.array([va0, 0.0]))
    n = 0
    for i in range(n_max):
        t = t0 + i * Te
        if replanning:
            tf = controller.trajectory.tf
            t_stop = controller.time_offset + tf + margin_s if t_end_given is None else t_end
            if t > t_stop + 1e-9:
                break
        y = plant.output()
        u = controller.step(t, y)
        info = controller.info
        if replanning:   # after the step: a switch happens inside it
            REF[i] = controller.reference_index
            tf = controller.trajectory.tf
        T[i] = t
        Y[i] = y
        U[i] = u
        TAU[i] = info.tau
        TAUC[i] = info.tau_c
        ALPHA[i] = info.alpha
        CELL[i] = info.cell
        SOLVE[i] = info.solve_s
        STATUS[i] = info.status
        r = controller.record
        if r:
            for k, v in r.items():
                a = rec.get(k)
                if a is None:
                    a = rec[k] = np.full((n_max,) + np.shape(v), np.nan)
                a[i] = v
        n = i + 1
        if info.tau >= tf - 1e-9:
            end = "end of reference"
            break
        tr_now = controller.trajectory if replanning else trajectory
        if not tr_now.is_level:   # the vertical reference at the controller's virtual time
            plant.command_altitude(float(tr_now.altitude_at(info.tau)[0]),
                                   float(tr_now.altitude_at(info.tau, 1)[0]))
        plant.step(u, Te)
        if plant.status != "ok":
            end = plant.status
            break
    wall = time.perf_counter() - wall0
    tau = TAU[:n]
    if replanning:
        # each step's reference is the one active at that step
        xr = np.empty((n, trajectory.system.n_x))
        ur = np.empty((n, trajectory.system.n_u))
        href = np.empty(n)
        for r, (_, tr_r) in enumerate(controller.references):
            sel = REF[:n] == r
            if sel.any():
                xr[sel], ur[sel] = tr_r.state_input(tau[sel])
                href[sel] = tr_r.altitude_at(tau[sel])
        rec["reference"] = REF[:n].astype(float)
        if not all(tr_r.is_level for _, tr_r in controller.references):
            rec["h_ref"] = href
    else:
        xr, ur = trajectory.state_input(tau)
        if not trajectory.is_level:
            rec["h_ref"] = trajectory.altitude_at(tau)
    m = {"plant": getattr(plant, "name", type(plant).__name__),
         "controller": controller.name,
         "t0": t0, "tf": tf, "t_end": t_end}
    if replanning:
        m["tf"] = controller.trajectory.tf
    if meta:
        m.update(meta)
    extras = {k: v[:n].copy() for k, v in rec.items()}
    return SimResult(T[:n].copy(), Y[:n].copy(), U[:n].copy(), xr, ur, tau.copy(), TAUC[:n].copy(),
                     ALPHA[:n].copy(), CELL[:n].copy(), SOLVE[:n].copy(), STATUS[:n].copy(),
                     float(Te), end, wall, m, extras)
