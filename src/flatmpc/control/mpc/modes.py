"""The MPC modes of the chapter: ``tracking`` (8.18)–(8.19), ``path`` (8.20)–(8.21),
``speed`` (8.22) and ``speed-linear`` (8.23)–(8.34).

Each mode is a configuration of :class:`~flatmpc.control.mpc.controller.MPCController`: a clock
(:mod:`flatmpc.control.mpc.clock`) and a plan strategy (:mod:`flatmpc.control.mpc.plans`). They share
the linearization tables and Voronoi cells, the wind estimate and the wind-aware
reference, the wind-feasible timing, the Riccati terminal cost and the OSQP core
:class:`~flatmpc.control.mpc.qp.LinearMPC` with its fallback.

=================  ==================================================  ==============
mode               clock                                               plan
=================  ==================================================  ==============
``tracking``       nominal; re-timed past ``tracking_retime``          α = 1
``path``           re-timed by (8.20) (past ``retime_threshold``)      α = 1
``speed``          re-timed                                            α search
``speed-linear``   re-timed, advanced by (8.34) with the planned α     α as QP input
=================  ==================================================  ==============

``tracking`` — time-based tracking, (8.18)–(8.19)
    The reference is sampled at ``τ + t_s`` with ``τ`` advancing with time (at the
    wind-feasible rate σ when ``controller.timing = "wind-feasible"``). With a finite
    ``controller.tracking_retime`` (default 2 m) its clock is re-initialised by (8.20)
    whenever the vehicle is farther than that from its reference point (the path modes'
    clock under a threshold, counted as ``retimings`` in the metrics); ``inf`` is the
    chapter's literal tracking (``paper-literal``).

Default tracking problem
    The chapter's literal problem (``paper-literal``: prediction step ``Te = 0.01 s``,
    ``N_p = 7``, no terminal cost, no wind) follows the paper reference within 0.13 m
    without wind, but under 5 m/s from the east it ends 370 m off the path (3-DOF
    plant). The default keeps the chapter's ``R`` and makes the problem well posed: the
    **position weighed along and across the path** (``Q_frame = "path"``, 10 along and
    300 across the cell's ground track, for the chapter's 100 on the north and east
    errors), a **wind-aware reference** (``wind_reference``: heading, airspeed and bank
    from ``ż − ŵ``, ``ŵ`` estimated from the measurements), a **wind-feasible timing**
    (``timing``: the path flown at ``σ = dτ/dt <= 1`` so that its airspeed stays below
    the limit and changes no faster than the rate limit), the **wind terms of (8.35)**
    in the prediction model (``wind_model``), a 9 s look-ahead of 20 stages (4 of 0.25 s,
    16 of 0.5 s; ``prediction_dt = "auto"``), RK4, the model expanded about the
    reference (``affine = "reference"``), a **Riccati terminal cost** of the local
    linearization and an **input-rate penalty** ``S = R · (1 s)²``; on a plant whose turn
    lags its bank command (the 6-DOF one, identified by :func:`flatmpc.make_controller`) the QP plans from the
    state that delay ahead, plus the lag of the vehicle's drift behind a side gust
    (``response_delay_s + gust_lag_s``, :meth:`MPCController._lead`).
    ``benchmarks/bench_mpc.py --study`` prints the effect of switching each choice off.

``path`` — closest-point re-timing, (8.20)–(8.21)
    Every step (or, with ``controller.retime_threshold > 0``, only when the vehicle is
    farther than the threshold from its reference point) the virtual time is the time of
    the closest point of the reference, searched forward only (:class:`~flatmpc.control.closest_point.Retimer`).
    The stages of the horizon take the reference at ``τ_c + t_s`` (``t_s`` the stage times
    ``Σ dt``; (8.21) with ``T_e`` the prediction step), flown at the wind-feasible rate
    ``σ(τ)`` of the tracking controller when ``controller.timing = "wind-feasible"``.

``speed`` — the speed-profile factor α of (8.22)
    The reference of stage s is taken at ``τ_c + α t_s`` (the same path flown at α times
    its speed), with α chosen each step by a scalar search on the QP's cost
    (:class:`~flatmpc.control.mpc.plans.SpeedSearch` describes the search).

``speed-linear`` — the variable-sampling model, (8.23)–(8.34)
    α becomes a third QP input per stage, ``α_s``, with the bounds
    ``controller.alpha_bounds`` (the chapter's (0, 1] is one choice), the cost
    ``alpha_weight · (α_s − 1)²`` of (8.33) and no rate limit. Its column in the
    prediction model is ``B2`` of (8.29), linearized at ``(x^j, u^j, α^j = 1)`` — the
    Voronoi cell's point — by :func:`~flatmpc.control.mpc.varsampling.alpha_linearization`, in the
    **Taylor** form ``B2 = dt · f(x^j, u^j, w) = ∂f_d/∂α`` (``PathSettings.b2_form``).
    The chapter's printed (8.32), ``dt (f − f_x x^j − f_u u^j)``, is not ``∂f_d/∂α``:
    it carries ``−dt f_x x^j``, which for the UAV grows with the numerical value of the
    heading ``Ψ^j`` (a 2π re-labelling of the heading changes the model), so it is kept
    only as an option for comparison. The x and u columns are the tracking model's (at
    α^j = 1 they are (8.30)–(8.31)), so with α fixed at 1 the QP is exactly the ``path``
    QP. The reference is sampled on the nominal virtual-time grid — (8.34)'s
    ``τ(k+s+1) = τ(k+s) + α T_e`` at the linearization point α^j = 1, like every other
    α-dependence the linear model (8.28) freezes at α^j — so α acts in the prediction
    as a stretch of the vehicle's step relative to the reference's. Between two steps
    the virtual time advances by (8.34), ``τ ← τ + α(k) σ T_e``, unless the step re-times.


Measured (3-DOF plant, paper reference, default controller; ``benchmarks/table_modes.py``)
    Under no wind, 5 m/s from the east and 8 m/s from the south-west and the north, the
    path error rms of ``path`` is 2–3 mm under every wind, while ``tracking``'s grows from
    3 mm without wind to 7–8 mm under wind (it lags along the path and cuts the turns a
    little): re-timing does make the error insensitive to the wind (the chapter's claim),
    at a millimetre scale once the reference is wind-aware and wind-feasibly timed.
    ``speed`` and ``speed-linear`` are within a few per cent of ``path`` (the chapter's
    "no discernible difference"). The L1 baseline: 5 mm, 0.16 m, 6.4 m and 0.34 m. The
    printed (8.32) as the α column (``b2_form = "chapter"``) leaves the path by 2.2 m rms
    (7.9 m max) under 5 m/s from the east, 700 times the Taylor form's 3.1 mm; the
    adaptive horizon changes the rms by a few per cent.
"""

from __future__ import annotations

import numpy as np

from flatmpc.control.mpc.clock import Clock, NominalClock, RetimedClock
from flatmpc.control.mpc.controller import MPCController
from flatmpc.control.mpc.plans import FixedSpeed, SpeedInput, SpeedSearch

__all__ = ["PathMPC", "SpeedLinearMPC", "SpeedMPC", "TrackingMPC"]


def _tracking_clock(c: MPCController) -> Clock:
    thr = float(c.settings.tracking_retime)
    if np.isinf(thr):
        return NominalClock(c.models)
    return RetimedClock(c.trajectory, c.models, c.Te, c.path, thr)


def _path_clock(c: MPCController) -> Clock:
    return RetimedClock(c.trajectory, c.models, c.Te, c.path, float(c.settings.retime_threshold))


class TrackingMPC(MPCController):
    """The ``tracking`` mode: nominal clock (re-timed past ``settings.tracking_retime``), α = 1.

    Parameters as :class:`~flatmpc.control.mpc.controller.MPCController` (without ``clock`` and
    ``plan``).
    """

    name = "tracking"
    make_clock = staticmethod(_tracking_clock)
    plan_strategy = FixedSpeed


class PathMPC(MPCController):
    """The ``path`` mode: closest-point re-timing (8.20) and the MPC (8.21), α = 1.

    ``settings.retime_threshold`` sets the re-timing policy; ``clock.retimer`` is the
    virtual clock (``tau``, ``distance``), ``clock.capture_offset(d)`` the capture schedule.
    """

    name = "path"
    make_clock = staticmethod(_path_clock)
    plan_strategy = FixedSpeed


class SpeedMPC(MPCController):
    """The ``speed`` mode: the speed-profile factor α of (8.22) by a scalar search
    (:class:`~flatmpc.control.mpc.plans.SpeedSearch`: ``strategy.cost``, ``strategy.evaluations``,
    ``strategy.cost_at(α)``); ``info.alpha`` is the α applied."""

    name = "speed"
    make_clock = staticmethod(_path_clock)
    plan_strategy = SpeedSearch


class SpeedLinearMPC(MPCController):
    """The ``speed-linear`` mode: α as a QP input through the variable-sampling model
    (:class:`~flatmpc.control.mpc.plans.SpeedInput`); ``info.alpha`` is the first stage's α,
    which advances the virtual time by (8.34) when the step does not re-time;
    ``last_solution.u[:, 2]`` is the α of every stage."""

    name = "speed-linear"
    make_clock = staticmethod(_path_clock)
    plan_strategy = SpeedInput
