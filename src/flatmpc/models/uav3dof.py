"""The 3-DOF coordinated-turn UAV (8.35) and its flat maps (8.36)–(8.37).

State ``x = (x, y, Ψ)`` (north, east [m], heading [rad] from north toward east), input
``u = (v_a, Φ)`` (airspeed [m/s], bank [rad], positive turns right), wind
``d = (d_x, d_y)`` [m/s]::

    ẋ = v_a cos Ψ + d_x,   ẏ = v_a sin Ψ + d_y,   Ψ̇ = g tan Φ / v_a.

Flat output ``z = (x, y)``. The flat maps describe the *air-relative* motion; with
``wind`` given, the maps use ``ż − d`` (wind-aware maps), otherwise ``ż`` as in the
chapter. Heading is computed with ``atan2`` and unwrapped along time, so it is correct
for every direction of flight (the chapter's ``arctan`` breaks when ż1 < 0).
"""

from __future__ import annotations

import numpy as np

from flatmpc.models.flat import FlatSystem

__all__ = ["UAV3DOF", "G", "closed_form_step", "is_builtin_uav", "wind_flat_maps"]

#: Gravitational acceleration [m/s²].
G = 9.81
_TWO_PI = 2.0 * np.pi
_INV_TWO_PI = 1.0 / _TWO_PI


class UAV3DOF(FlatSystem):
    """Coordinated-turn kinematic UAV (8.35), differentially flat in ``z = (x, y)``."""

    n_x = 3
    n_u = 2
    n_z = 2
    q = 2
    state_names = ("x", "y", "psi")
    input_names = ("v_a", "phi")
    angle_states = (2,)

    def __init__(self, g: float = G) -> None:
        self.g = float(g)

    # --- flat maps -----------------------------------------------------------------
    def state(self, flags: np.ndarray) -> np.ndarray:
        """Φ0 (8.36): ``(z1, z2, atan2(ż2, ż1))``, heading unwrapped along the time axis."""
        z, zd = flags[0], flags[1]
        psi = np.unwrap(np.arctan2(zd[:, 1], zd[:, 0]))
        return np.column_stack([z[:, 0], z[:, 1], psi])

    def input(self, flags: np.ndarray) -> np.ndarray:
        """Φ1 (8.37): ``(|ż|, atan((z̈2 ż1 − ż2 z̈1) / (g |ż|)))``."""
        zd, zdd = flags[1], flags[2]
        v = np.hypot(zd[:, 0], zd[:, 1])
        num = zdd[:, 1] * zd[:, 0] - zd[:, 1] * zdd[:, 0]
        return np.column_stack([v, np.arctan(num / (self.g * v))])

    def input_rate(self, flags: np.ndarray) -> np.ndarray:
        """Analytic ``(v̇_a, Φ̇)`` from flags up to the third derivative."""
        zd, zdd, zddd = flags[1], flags[2], flags[3]
        v = np.hypot(zd[:, 0], zd[:, 1])
        vdot = (zd[:, 0] * zdd[:, 0] + zd[:, 1] * zdd[:, 1]) / v
        n = zd[:, 0] * zdd[:, 1] - zd[:, 1] * zdd[:, 0]
        ndot = zd[:, 0] * zddd[:, 1] - zd[:, 1] * zddd[:, 0]
        r = n / (self.g * v)
        rdot = (ndot * v - n * vdot) / (self.g * v * v)
        return np.column_stack([vdot, rdot / (1.0 + r * r)])

    # --- dynamics --------------------------------------------------------------------
    def dynamics(self, x: np.ndarray, u: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """Right-hand side of (8.35), vectorised over leading axes of ``x`` and ``u``."""
        x = np.asarray(x, float)
        u = np.asarray(u, float)
        psi = x[..., 2]
        va = u[..., 0]
        phi = u[..., 1]
        out = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (3,)))
        out[..., 0] = va * np.cos(psi)
        out[..., 1] = va * np.sin(psi)
        out[..., 2] = self.g * np.tan(phi) / va
        if d is not None:
            out[..., 0] += d[..., 0]
            out[..., 1] += d[..., 1]
        return out

    def jacobians(self, x: np.ndarray, u: np.ndarray,
                  d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Analytic ``(∂f/∂x (3, 3), ∂f/∂u (3, 2))``; the wind enters additively."""
        psi = float(x[2])
        va, phi = float(u[0]), float(u[1])
        c, s = np.cos(psi), np.sin(psi)
        fx = np.array([[0.0, 0.0, -va * s], [0.0, 0.0, va * c], [0.0, 0.0, 0.0]])
        fu = np.array([
            [c, 0.0],
            [s, 0.0],
            [-self.g * np.tan(phi) / va**2, self.g / (va * np.cos(phi) ** 2)],
        ])
        return fx, fu

    def jacobians_batch(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`jacobians` over ``x (n, 3)``, ``u (n, 2)`` → ``(n,3,3), (n,3,2)``."""
        psi = x[:, 2]
        va, phi = u[:, 0], u[:, 1]
        c, s = np.cos(psi), np.sin(psi)
        n = x.shape[0]
        fx = np.zeros((n, 3, 3))
        fx[:, 0, 2] = -va * s
        fx[:, 1, 2] = va * c
        fu = np.zeros((n, 3, 2))
        fu[:, 0, 0] = c
        fu[:, 1, 0] = s
        fu[:, 2, 0] = -self.g * np.tan(phi) / va**2
        fu[:, 2, 1] = self.g / (va * np.cos(phi) ** 2)
        return fx, fu


def is_builtin_uav(system: object) -> bool:
    """True for the built-in UAV with its own dynamics and maps (closed-form fast paths)."""
    t = type(system)
    return (isinstance(system, UAV3DOF) and t.dynamics is UAV3DOF.dynamics
            and t.state is UAV3DOF.state and t.input is UAV3DOF.input)


def closed_form_step(system: UAV3DOF, x: np.ndarray, u: np.ndarray, dt: float, method: str,
              d: np.ndarray | None, u_end: np.ndarray | None = None) -> np.ndarray:
    """``f^d`` of (8.35) in closed form (what :func:`flatmpc.control.mpc.discretize.discretize` computes).

    With the input held (``u_end`` None), ``Ψ`` grows linearly, so RK4's four stages reduce
    to Simpson's rule on the heading (identical to the generic RK4). With ``u_end`` the
    input is interpolated linearly from ``u`` to ``u_end`` over the step (RK4's stages at
    ``u``, the midpoint and ``u_end``; Euler ignores ``u_end``).
    """
    va = u[..., 0]
    psi = x[..., 2]
    r = system.g * np.tan(u[..., 1]) / va
    out = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (3,)))
    if method == "euler":
        out[..., 0] = x[..., 0] + dt * va * np.cos(psi)
        out[..., 1] = x[..., 1] + dt * va * np.sin(psi)
        out[..., 2] = psi + dt * r
    elif u_end is None:
        pm = psi + 0.5 * dt * r
        pe = psi + dt * r
        k = dt / 6.0 * va
        out[..., 0] = x[..., 0] + k * (np.cos(psi) + 4.0 * np.cos(pm) + np.cos(pe))
        out[..., 1] = x[..., 1] + k * (np.sin(psi) + 4.0 * np.sin(pm) + np.sin(pe))
        out[..., 2] = psi + dt * r
    else:
        # generic RK4 with u(t) linear: ψ̇ depends on u only, so k2 = k3 for the heading
        vm = 0.5 * (va + u_end[..., 0])
        rm = system.g * np.tan(0.5 * (u[..., 1] + u_end[..., 1])) / vm
        v1 = u_end[..., 0]
        r1 = system.g * np.tan(u_end[..., 1]) / v1
        p2 = psi + 0.5 * dt * r
        p3 = psi + 0.5 * dt * rm
        p4 = psi + dt * rm
        k = dt / 6.0
        out[..., 0] = x[..., 0] + k * (va * np.cos(psi) + 2.0 * vm * (np.cos(p2) + np.cos(p3))
                                       + v1 * np.cos(p4))
        out[..., 1] = x[..., 1] + k * (va * np.sin(psi) + 2.0 * vm * (np.sin(p2) + np.sin(p3))
                                       + v1 * np.sin(p4))
        out[..., 2] = psi + k * (r + 4.0 * rm + r1)
    if d is not None:
        out[..., 0] += dt * d[..., 0]
        out[..., 1] += dt * d[..., 1]
    return out


def wind_flat_maps(px: np.ndarray, py: np.ndarray, vx: np.ndarray, vy: np.ndarray,
                  ax: np.ndarray, ay: np.ndarray, psi_branch: np.ndarray,
                  g: float) -> tuple[np.ndarray, np.ndarray]:
    """The 3-DOF UAV's flat maps (8.36)–(8.37) in closed form, air-relative.

    ``x = (p, atan2(v_y, v_x))``, ``u = (|v|, atan((a_y v_x − v_y a_x) / (g |v|)))`` for the
    air-relative velocity ``v = ż − w`` and the acceleration ``a = z̈`` (a steady wind
    does not change it), the heading moved by ``2πk`` to the branch nearest
    ``psi_branch``. All arguments ``(m,)``; returns ``x (m, 3)``, ``u (m, 2)``.
    """
    m = vx.shape[0]
    x = np.empty((m, 3))
    u = np.empty((m, 2))
    x[:, 0] = px
    x[:, 1] = py
    psi = np.arctan2(vy, vx)
    x[:, 2] = psi + _TWO_PI * np.round((psi_branch - psi) * _INV_TWO_PI)
    v = np.hypot(vx, vy)
    u[:, 0] = v
    u[:, 1] = np.arctan((ay * vx - vy * ax) / (g * v))
    return x, u
