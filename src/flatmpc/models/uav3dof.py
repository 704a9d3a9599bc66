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

from ..flat import FlatSystem

__all__ = ["UAV3DOF", "G"]

#: Gravitational acceleration [m/s²].
G = 9.81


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
            out[..., 0] += d[0]
            out[..., 1] += d[1]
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
