"""Differentially flat systems: the maps Φ0 (state) and Φ1 (input) of (8.2)–(8.3).

A flat system is described by its dimensions and two maps from the *flat flags*
(the flat output and its time derivatives) to the state and the input. Flags are
passed as one array ``flags`` of shape ``(q + 1, n_t, n_z)``: ``flags[i]`` is the
i-th time derivative of z at ``n_t`` instants. Every map is vectorised over time.

Users plug in their own system by subclassing :class:`FlatSystem` and implementing
:meth:`state`, :meth:`input` and :meth:`dynamics`; :meth:`jacobians` then defaults to
central finite differences, and the linearization stage works unchanged.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

__all__ = ["FlatSystem"]


class FlatSystem(ABC):
    """Interface of a differentially flat system ``ẋ = f(x, u, d)``.

    Attributes
    ----------
    n_x, n_u, n_z : int
        State, input and flat-output dimensions (``n_z == n_u`` for a flat system).
    q : int
        Highest derivative of z that :meth:`state` and :meth:`input` need.
    state_names, input_names : tuple of str
        Names used in reports and CSV headers.
    angle_states : tuple of int
        Indices of states that are angles (wrapped when comparing states).
    """

    n_x: int
    n_u: int
    n_z: int
    q: int
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    angle_states: tuple[int, ...] = ()

    @abstractmethod
    def state(self, flags: np.ndarray) -> np.ndarray:
        """Φ0: flags ``(≥q+1, n_t, n_z)`` → states ``(n_t, n_x)``."""

    @abstractmethod
    def input(self, flags: np.ndarray) -> np.ndarray:
        """Φ1: flags ``(≥q+1, n_t, n_z)`` → inputs ``(n_t, n_u)``."""

    def input_rate(self, flags: np.ndarray) -> np.ndarray:
        """Time derivative of Φ1 from flags ``(≥q+2, n_t, n_z)`` → ``(n_t, n_u)``.

        The default differentiates Φ1 along the flags by the chain rule with central
        finite differences; subclasses give the analytic form.
        """
        h = 1e-6
        out = np.zeros((flags.shape[1], self.n_u))
        # d/dt Φ1(z, ż, ..., z^(q)) = Σ_i ∂Φ1/∂z^(i) · z^(i+1)
        for i in range(self.q + 1):
            fp = flags[: self.q + 1].copy()
            fm = flags[: self.q + 1].copy()
            fp[i] += h * flags[i + 1]
            fm[i] -= h * flags[i + 1]
            out += (self.input(fp) - self.input(fm)) / (2 * h)
        return out

    @abstractmethod
    def dynamics(self, x: np.ndarray, u: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """Continuous-time right-hand side ``f(x, u, d)``, vectorised over leading axes."""

    def jacobians(self, x: np.ndarray, u: np.ndarray,
                  d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(∂f/∂x, ∂f/∂u)`` at ``x (n_x,)``, ``u (n_u,)``; central finite differences."""
        x = np.asarray(x, float)
        u = np.asarray(u, float)
        hx = 1e-6 * np.maximum(1.0, np.abs(x))
        hu = 1e-6 * np.maximum(1.0, np.abs(u))
        ex = np.diag(hx)
        eu = np.diag(hu)
        fx = (self.dynamics(x + ex, u, d) - self.dynamics(x - ex, u, d)).T / (2 * hx)
        fu = (self.dynamics(x[None, :], u + eu, d) - self.dynamics(x[None, :], u - eu, d)).T / (2 * hu)
        return fx, fu
