"""Discretization and linearization of a flat system's model, and the wind-aware reference.

The continuous model ``ẋ = f(x, u, d)`` of a :class:`~flatmpc.models.flat.FlatSystem` is
discretized with a step ``dt`` (explicit Euler (8.7) or classical RK4, Remark 8.4) into
``x⁺ = f^d(x, u, d)`` (:func:`discretize`), with its Jacobians (8.11)
(:func:`discrete_jacobians`, :func:`wind_jacobian`) and a batch of discrete Riccati
solutions for terminal costs (:func:`dare_batch`). The table of such models along a
reference, with its Voronoi cells, is :mod:`flatmpc.control.mpc.linearization`.

Wind-aware references
---------------------
For a system whose flat output is the horizontal position (``n_z == 2``, such as the UAV
(8.35)) the flat maps (8.36)–(8.37) describe the air-relative motion; under a steady wind
``w`` the reference state and input follow from the flags with ``ż`` replaced by
``ż − w`` (:func:`air_relative_reference`). Headings are pinned to the branch of the
no-wind reference so that they stay continuous.
"""

from __future__ import annotations


import numpy as np

from flatmpc.errors import ScenarioError, SolverError
from flatmpc.models.flat import FlatSystem
from flatmpc.models.uav3dof import closed_form_step, is_builtin_uav, wind_flat_maps

__all__ = [
    "METHODS",
    "WIND_DIM",
    "air_relative_reference",
    "check_dt",
    "check_method",
    "continuous_jacobians",
    "dare_batch",
    "discrete_jacobians",
    "discretize",
    "wind_jacobian",
]

#: Discretization methods accepted by :func:`discretize` and :func:`discrete_jacobians`.
METHODS = ("euler", "rk4")

#: Dimension of the wind vector ``d = (d_x, d_y)`` passed to ``FlatSystem.dynamics``.
WIND_DIM = 2

_FD_STEP_D = 1e-4   # m/s, wind finite-difference step (f is affine in d for the UAV)


def check_method(method: str) -> None:
    if method not in METHODS:
        raise ScenarioError(f"method: expected one of {METHODS}, got {method!r}")


def check_dt(dt: float) -> float:
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not np.isfinite(dt) or dt <= 0:
        raise ScenarioError(f"dt: expected a finite step > 0 s, got {dt!r}")
    return float(dt)


# --------------------------------------------------------------------------- discretization
def discretize(system: FlatSystem, x: np.ndarray, u: np.ndarray, dt: float,
               method: str = "euler", d: np.ndarray | None = None,
               u_end: np.ndarray | None = None) -> np.ndarray:
    """One step of the discretized model ``f^d(x, u, d)``, vectorised over leading axes.

    Parameters
    ----------
    system : FlatSystem
        Provides ``dynamics(x, u, d)``.
    x : ndarray (..., n_x)
        States.
    u : ndarray (..., n_u)
        Inputs, held constant over the step (or its start value, see ``u_end``).
    dt : float
        Step [s], > 0.
    method : {"euler", "rk4"}
        Explicit Euler (8.7) or classical fourth-order Runge–Kutta.
    d : ndarray (2,), optional
        Constant wind.
    u_end : ndarray (..., n_u), optional
        Input at the end of the step: the input is then interpolated linearly from ``u``
        to ``u_end`` (RK4 evaluates it at the start, the midpoint and the end; Euler
        uses ``u``).

    Returns
    -------
    ndarray (..., n_x)
        ``x(t + dt)``.
    """
    check_method(method)
    dt = check_dt(dt)
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    if u_end is not None:
        u_end = np.asarray(u_end, float)
        if u_end.shape != u.shape:
            raise ScenarioError(f"u_end: expected the shape of u {u.shape}, got {u_end.shape}")
    if is_builtin_uav(system):
        return closed_form_step(system, x, u, dt, method, d, u_end)  # type: ignore[arg-type]
    f = system.dynamics
    if method == "euler":
        return x + dt * f(x, u, d)
    um = u if u_end is None else 0.5 * (u + u_end)
    k1 = f(x, u, d)
    k2 = f(x + 0.5 * dt * k1, um, d)
    k3 = f(x + 0.5 * dt * k2, um, d)
    k4 = f(x + dt * k3, u if u_end is None else u_end, d)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def continuous_jacobians(system: FlatSystem, x: np.ndarray, u: np.ndarray,
                         d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(∂f/∂x (n, n_x, n_x), ∂f/∂u (n, n_x, n_u))`` at ``n`` points ``x (n, n_x)``, ``u (n, n_u)``.

    Uses the system's vectorised ``jacobians_batch(x, u)`` when it has one (the built-in
    UAV: analytic, the wind enters additively), otherwise its per-point ``jacobians``
    (central finite differences by default).
    """
    x = np.atleast_2d(np.asarray(x, float))
    u = np.atleast_2d(np.asarray(u, float))
    batch = getattr(system, "jacobians_batch", None)
    if batch is not None:
        fx, fu = batch(x, u)
        return np.asarray(fx, float), np.asarray(fu, float)
    n = x.shape[0]
    fx = np.empty((n, system.n_x, system.n_x))
    fu = np.empty((n, system.n_x, system.n_u))
    for i in range(n):  # built once per table, not in the control loop
        fx[i], fu[i] = system.jacobians(x[i], u[i], d)
    return fx, fu


def discrete_jacobians(system: FlatSystem, x: np.ndarray, u: np.ndarray, dt: float,
                       method: str = "euler", d: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Values and Jacobians (8.11) of ``f^d`` at ``n`` points, vectorised.

    Parameters
    ----------
    system : FlatSystem
    x : ndarray (n, n_x)
    u : ndarray (n, n_u)
    dt : float
        Step [s].
    method : {"euler", "rk4"}
        For RK4 the Jacobian of the RK4 map is formed exactly by the chain rule through
        the four stages.
    d : ndarray (2,), optional
        Constant wind.

    Returns
    -------
    fd : ndarray (n, n_x)
        ``f^d(x, u, d)``.
    A : ndarray (n, n_x, n_x)
        ``∂f^d/∂x``.
    B : ndarray (n, n_x, n_u)
        ``∂f^d/∂u``.
    """
    check_method(method)
    dt = check_dt(dt)
    x = np.atleast_2d(np.asarray(x, float))
    u = np.atleast_2d(np.asarray(u, float))
    n, nx = x.shape
    eye = np.broadcast_to(np.eye(nx), (n, nx, nx))
    f = system.dynamics
    k1 = f(x, u, d)
    j1x, j1u = continuous_jacobians(system, x, u, d)
    if method == "euler":
        return x + dt * k1, eye + dt * j1x, dt * j1u
    h = dt
    x2 = x + 0.5 * h * k1
    fx2, fu2 = continuous_jacobians(system, x2, u, d)
    k2 = f(x2, u, d)
    j2x = fx2 @ (eye + 0.5 * h * j1x)
    j2u = fx2 @ (0.5 * h * j1u) + fu2
    x3 = x + 0.5 * h * k2
    fx3, fu3 = continuous_jacobians(system, x3, u, d)
    k3 = f(x3, u, d)
    j3x = fx3 @ (eye + 0.5 * h * j2x)
    j3u = fx3 @ (0.5 * h * j2u) + fu3
    x4 = x + h * k3
    fx4, fu4 = continuous_jacobians(system, x4, u, d)
    k4 = f(x4, u, d)
    j4x = fx4 @ (eye + h * j3x)
    j4u = fx4 @ (h * j3u) + fu4
    fd = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    A = eye + (h / 6.0) * (j1x + 2.0 * j2x + 2.0 * j3x + j4x)
    B = (h / 6.0) * (j1u + 2.0 * j2u + 2.0 * j3u + j4u)
    return fd, A, B


def wind_jacobian(system: FlatSystem, x: np.ndarray, u: np.ndarray, dt: float,
                  method: str = "euler", d: np.ndarray | None = None) -> np.ndarray:
    """``E = ∂f^d/∂d (n, n_x, 2)`` by central differences (exact when f is affine in d)."""
    x = np.atleast_2d(np.asarray(x, float))
    u = np.atleast_2d(np.asarray(u, float))
    d0 = np.zeros(WIND_DIM) if d is None else np.asarray(d, float)
    out = np.empty((x.shape[0], system.n_x, WIND_DIM))
    for i in range(WIND_DIM):
        e = np.zeros(WIND_DIM)
        e[i] = _FD_STEP_D
        out[:, :, i] = (discretize(system, x, u, dt, method, d0 + e)
                        - discretize(system, x, u, dt, method, d0 - e)) / (2 * _FD_STEP_D)
    return out


def dare_batch(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
               tol: float = 1e-12, max_iter: int = 100) -> np.ndarray:
    """Stabilizing solutions of ``n`` discrete algebraic Riccati equations at once.

    ``X = AᵀXA − AᵀXB (R + BᵀXB)⁻¹ BᵀXA + Q`` for ``A (n, n_x, n_x)``, ``B (n, n_x, n_u)``
    and common ``Q (n_x, n_x)``, ``R (n_u, n_u)``, by the structure-preserving doubling
    algorithm (quadratic convergence; Chu, Fan, Lin, Wang 2004), vectorised over ``n``.

    Raises
    ------
    SolverError
        If it does not converge in ``max_iter`` doublings (not stabilizable/detectable).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    nx = A.shape[-1]
    eye = np.eye(nx)
    Ak = A.copy()
    Gk = B @ np.linalg.solve(R, np.swapaxes(B, -1, -2))
    Hk = np.broadcast_to(np.asarray(Q, float), A.shape).copy()
    for _ in range(max_iter):
        W = eye + Gk @ Hk
        WA = np.linalg.solve(W, Ak)                     # W⁻¹ A
        WG = np.linalg.solve(W, Gk)                     # W⁻¹ G
        At = np.swapaxes(Ak, -1, -2)
        H_new = Hk + At @ Hk @ WA
        Gk = Gk + Ak @ WG @ At
        Ak = Ak @ WA
        dH = np.max(np.abs(H_new - Hk)) / max(1.0, float(np.max(np.abs(H_new))))
        Hk = H_new
        if dH < tol:
            return 0.5 * (Hk + np.swapaxes(Hk, -1, -2))
    raise SolverError(f"dare_batch: no convergence in {max_iter} doublings "
                      f"(is (A, B) stabilizable and (A, Q) detectable?)")


# --------------------------------------------------------------------------- references
def air_relative_reference(system: FlatSystem, flags: np.ndarray, wind: np.ndarray | None,
                           psi_branch: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Reference state and input from flat flags, with the wind-aware maps.

    Parameters
    ----------
    system : FlatSystem
        Flat system whose flat output is the horizontal position when ``wind`` is given.
    flags : ndarray (≥ q+1, n_t, n_z)
        ``z, ż, z̈, ...`` at ``n_t`` instants (ground-relative).
    wind : ndarray (2,) or None
        Steady wind; ``None`` or zeros gives the chapter's maps (8.36)–(8.37).
    psi_branch : ndarray (n_t, n_x), optional
        States whose angle entries give the branch (nearest ``2πk``) of the returned
        angles, e.g. the no-wind reference; default: the maps' own branch.

    Returns
    -------
    x : ndarray (n_t, n_x)
    u : ndarray (n_t, n_u)
    """
    fl = flags[: system.q + 1]
    has_wind = wind is not None and bool(np.any(np.asarray(wind) != 0.0))
    if psi_branch is not None and is_builtin_uav(system):
        # closed form of (8.36)–(8.37) with ż − w, heading pinned to the given branch
        zd, zdd = fl[1], fl[2]
        vx = zd[:, 0] - wind[0] if has_wind else zd[:, 0]       # type: ignore[index]
        vy = zd[:, 1] - wind[1] if has_wind else zd[:, 1]       # type: ignore[index]
        return wind_flat_maps(fl[0][:, 0], fl[0][:, 1], vx, vy, zdd[:, 0], zdd[:, 1],
                             psi_branch[:, 2], system.g)  # type: ignore[attr-defined]
    if has_wind:
        if system.n_z != WIND_DIM:
            raise ScenarioError(
                f"wind: wind-aware flat maps need a horizontal-position flat output (n_z = 2), "
                f"got n_z = {system.n_z}")
        fl = fl.copy()
        fl[1] -= np.asarray(wind, float)
    x = system.state(fl)
    u = system.input(fl)
    if psi_branch is not None:
        for i in system.angle_states:
            x[:, i] += 2 * np.pi * np.round((psi_branch[:, i] - x[:, i]) / (2 * np.pi))
    return x, u
