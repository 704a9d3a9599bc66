"""The variable-sampling model of Sect. 8.4.3: eqs (8.23)–(8.34) and Remark 8.8.

The speed-profile factor α stretches one nominal sampling period ``Te`` into
``α·Te`` (8.23). With explicit Euler (8.24) the discrete model is::

    x(k+1) = f_d(x, u, α) = x + α·Te·f(x, u, d).                              (8.24)

Linear models for a QP with α as an extra input, around ``l^j = (x^j, u^j, α^j)``:

* the **bilinear** model (8.27): the continuous dynamics linearized in (x, u) (8.26),
  then substituted into (8.24)::

      x+ = x + α·Te·[f^j + f_x (x − x^j) + f_u (u − u^j)];

  the chapter prints (8.27) with α^j on the x and u terms, which makes it identical to
  (8.28) and contradicts the sentence after it ("a bilinear model ... a further
  approximation (α(k) = α^j in the second and third terms) leads to (8.28)"); this
  module implements the bilinear model that sentence describes;
* the chapter's **linear** model (8.28)–(8.32), α frozen at α^j in the x and u terms::

      x+ = A x + B1 u + B2 α,   A = I + α^j Te f_x,   B1 = α^j Te f_u,
                                B2 = Te (f^j − f_x x^j − f_u u^j);

* the first-order **Taylor** model of (8.24) in (x, u, α) (``form="taylor"``, the
  default)::

      x+ = A x + B1 u + B2 α + c,   B2 = Te f^j,   c = −α^j Te (f_x x^j + f_u u^j),

  with the same A and B1. Both linear models agree with each other, and with the Euler
  model (8.13) of the tracking MPC, at ``α = α^j``. They differ in how α acts:
  the Taylor ``B2 = ∂f_d/∂α`` stretches the step along the velocity, which is what
  (8.24) does; the chapter's B2 adds ``−α Te (f_x x^j + f_u u^j)``, a term that for the
  UAV grows with the numerical value of the heading ``Ψ^j`` (``f_x x^j`` has entries
  ``∓ v_a Ψ^j sin/cos Ψ^j``), so a 2π re-labelling of the heading changes the model.
  The chapter's form is kept (``form="chapter"``) for reproduction and comparison.

The virtual time of the prediction advances per stage as in (8.34),
``τ(k+s+1) = τ(k+s) + α·Te``, see :func:`virtual_times`; the horizon can be adapted as
in Remark 8.8, see :func:`adaptive_horizon`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.models.flat import FlatSystem

__all__ = ["f_d_alpha", "AlphaLinearization", "alpha_linearization", "bilinear_step",
           "virtual_times", "adaptive_horizon"]

_FORMS = ("taylor", "chapter")
_RULES = ("cumulative", "mean")


def _pos(name: str, v: object) -> float:
    if (isinstance(v, bool) or not isinstance(v, (int, float, np.floating))
            or not math.isfinite(v) or v <= 0):
        raise ScenarioError(f"{name}: expected a finite number > 0, got {v!r}")
    return float(v)


def _jac_batch(system: FlatSystem, x: np.ndarray, u: np.ndarray,
               d: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """``(f_x (n, nx, nx), f_u (n, nx, nu))``, vectorised when the system offers it."""
    batch = getattr(system, "jacobians_batch", None)
    if batch is not None:
        # the built-in UAV's wind enters additively, so its Jacobians do not depend on d
        return batch(x, u)
    pairs = [system.jacobians(xi, ui, d) for xi, ui in zip(x, u)]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def f_d_alpha(system: FlatSystem, x: np.ndarray, u: np.ndarray, alpha: float | np.ndarray,
              Te: float, d: np.ndarray | None = None) -> np.ndarray:
    """The variable-sampling Euler model (8.24): ``x + α·Te·f(x, u, d)``.

    Parameters
    ----------
    system : FlatSystem
        Provides ``dynamics(x, u, d)``.
    x : ndarray (..., n_x)
        States.
    u : ndarray (..., n_u)
        Inputs.
    alpha : float or ndarray (...,)
        Speed-profile factors (broadcast against the leading axes).
    Te : float
        Nominal sampling period [s].
    d : ndarray (n_d,), optional
        Disturbance (wind) passed to the dynamics.

    Returns
    -------
    ndarray (..., n_x)
        The successor states.
    """
    Te = _pos("Te", Te)
    x = np.asarray(x, float)
    a = np.asarray(alpha, float)[..., None]
    return x + a * Te * system.dynamics(x, np.asarray(u, float), d)


class AlphaLinearization(NamedTuple):
    """Linear variable-sampling model ``x+ = A x + B1 u + B2 α + c`` at n points.

    Attributes
    ----------
    A : ndarray (n, n_x, n_x)
        ``I + α^j Te f_x`` (8.30).
    B1 : ndarray (n, n_x, n_u)
        ``α^j Te f_u`` (8.31).
    B2 : ndarray (n, n_x)
        Input vector of α: ``Te f^j`` (Taylor) or (8.32) (chapter).
    c : ndarray (n, n_x)
        Constant term: ``−α^j Te (f_x x^j + f_u u^j)`` (Taylor) or 0 (chapter, where it
        is folded into ``B2 α``).
    """

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    c: np.ndarray


def alpha_linearization(system: FlatSystem, x_j: np.ndarray, u_j: np.ndarray, Te: float,
                        alpha_j: float | np.ndarray = 1.0, d: np.ndarray | None = None,
                        form: str = "taylor") -> AlphaLinearization:
    """Linearize (8.24) at points ``(x^j, u^j, α^j)``: the matrices of (8.29)–(8.32).

    Parameters
    ----------
    system : FlatSystem
        The model; ``jacobians_batch`` is used when it exists (the built-in UAV).
    x_j : ndarray (n, n_x)
        Linearization states (a single ``(n_x,)`` point is accepted).
    u_j : ndarray (n, n_u)
        Linearization inputs.
    Te : float
        Nominal sampling period [s].
    alpha_j : float or ndarray (n,)
        Nominal speed factors (the chapter uses 1).
    d : ndarray (n_d,), optional
        Disturbance (wind) in the dynamics; it enters ``f^j`` (hence B2).
    form : {"taylor", "chapter"}
        ``"taylor"``: first-order Taylor model of (8.24) in (x, u, α) — exact at
        ``(x^j, u^j)`` for every α, and ``B2 = ∂f_d/∂α``. ``"chapter"``: (8.29)–(8.32)
        as printed (``c = 0``). Both give the Euler model (8.13) at ``α = α^j``.

    Returns
    -------
    AlphaLinearization
        ``(A, B1, B2, c)`` with a leading axis of length n.

    Raises
    ------
    ScenarioError
        On mismatched shapes, a non-positive ``Te`` or ``alpha_j``, or an unknown form.
    """
    Te = _pos("Te", Te)
    if form not in _FORMS:
        raise ScenarioError(f"form: expected one of {_FORMS}, got {form!r}")
    x = np.atleast_2d(np.asarray(x_j, float))
    u = np.atleast_2d(np.asarray(u_j, float))
    if x.ndim != 2 or x.shape[1] != system.n_x:
        raise ScenarioError(f"x_j: expected shape (n, {system.n_x}), got {np.shape(x_j)}")
    if u.shape != (x.shape[0], system.n_u):
        raise ScenarioError(f"u_j: expected shape ({x.shape[0]}, {system.n_u}), "
                            f"got {np.shape(u_j)}")
    aj = np.broadcast_to(np.asarray(alpha_j, float), (x.shape[0],))
    if not np.all(np.isfinite(aj)) or np.any(aj <= 0):
        raise ScenarioError(f"alpha_j: expected finite values > 0, got {alpha_j!r}")
    fx, fu = _jac_batch(system, x, u, d)
    f = system.dynamics(x, u, d)
    lin = np.einsum("nij,nj->ni", fx, x) + np.einsum("nij,nj->ni", fu, u)
    s = (aj * Te)[:, None, None]
    A = np.eye(system.n_x)[None] + s * fx
    B1 = s * fu
    if form == "taylor":
        B2 = Te * f
        c = -(aj * Te)[:, None] * lin
    else:
        B2 = Te * (f - lin)
        c = np.zeros_like(B2)
    return AlphaLinearization(A, B1, B2, c)


def bilinear_step(system: FlatSystem, x: np.ndarray, u: np.ndarray, alpha: float | np.ndarray,
                  x_j: np.ndarray, u_j: np.ndarray, Te: float,
                  d: np.ndarray | None = None) -> np.ndarray:
    """The bilinear model (8.27): ``x + α Te [f^j + f_x (x − x^j) + f_u (u − u^j)]``.

    Parameters
    ----------
    system : FlatSystem
        The model.
    x, u : ndarray (n, n_x), (n, n_u)
        Current states and inputs.
    alpha : float or ndarray (n,)
        Speed factors.
    x_j, u_j : ndarray (n, n_x), (n, n_u)
        Linearization points.
    Te : float
        Nominal period [s].
    d : ndarray, optional
        Disturbance in the dynamics.

    Returns
    -------
    ndarray (n, n_x)
        Successor states. It is exact (equal to (8.24)) at ``(x, u) = (x^j, u^j)`` for
        every α, and equal to the chapter's linear (8.28) at ``α = α^j``.
    """
    Te = _pos("Te", Te)
    x = np.atleast_2d(np.asarray(x, float))
    u = np.atleast_2d(np.asarray(u, float))
    xj = np.atleast_2d(np.asarray(x_j, float))
    uj = np.atleast_2d(np.asarray(u_j, float))
    fx, fu = _jac_batch(system, xj, uj, d)
    f = system.dynamics(xj, uj, d)
    lin = f + np.einsum("nij,nj->ni", fx, x - xj) + np.einsum("nij,nj->ni", fu, u - uj)
    a = np.broadcast_to(np.asarray(alpha, float), (x.shape[0],))[:, None]
    return x + a * Te * lin


def virtual_times(tau_c: float, alpha: float | np.ndarray, Te: float, n: int | None = None,
                  tf: float | None = None) -> np.ndarray:
    """Virtual times of the prediction stages (8.34): ``τ_0 = τ_c``, ``τ_{s+1} = τ_s + α_s·Te``.

    Parameters
    ----------
    tau_c : float
        Closest-point time τ_c(k) (8.20) [s].
    alpha : float or ndarray (m,)
        One α for the whole horizon (the chapter's (8.34) prints ``α(k)``) or one per
        stage (the ``α(k+s)`` of (8.33)); a per-stage array shorter than ``n`` is extended
        by its last value.
    Te : float
        Nominal period [s].
    n : int, optional
        Number of steps; default ``len(alpha)`` (an array) — required for a scalar α.
    tf : float, optional
        Clip the times to ``tf`` (the end of the reference).

    Returns
    -------
    ndarray (n + 1,)
        ``τ_0 … τ_n``.
    """
    Te = _pos("Te", Te)
    a = np.atleast_1d(np.asarray(alpha, float))
    if a.ndim != 1 or a.size == 0:
        raise ScenarioError(f"alpha: expected a number or a non-empty 1-D array, got {alpha!r}")
    if n is None:
        if np.ndim(alpha) == 0:
            raise ScenarioError("n: required when alpha is a single number")
        n = a.size
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ScenarioError(f"n: expected an integer >= 0, got {n!r}")
    n = int(n)
    if a.size < n:
        a = np.concatenate([a, np.full(n - a.size, a[-1])])
    tau = float(tau_c) + Te * np.concatenate([[0.0], np.cumsum(a[:n])])
    return tau if tf is None else np.minimum(tau, float(tf))


def adaptive_horizon(alpha: float | np.ndarray, Np: int, n_max: int | None = None,
                     n_min: int = 1, rule: str = "cumulative") -> int:
    """Prediction horizon adapted to the speed profile, Remark 8.8 (well-posed reading).

    With a stretched step ``α_s·Te`` the N_p-step prediction covers ``Te Σ_{s<N_p} α_s``
    seconds instead of ``N_p Te``. The Remark prints the span as
    ``N_p Te Σ_{s=0}^{N_p−1} α(s)`` and the adapted horizon as
    ``min{n : n Te Σ_{s=0}^{N_p−1} α(s) ≥ N_p}``: seconds times a count on the left, a
    count on the right, and an extra factor ``N_p`` in the span — dimensionally
    inconsistent: taken literally, α ≡ 1, Te = 0.01 s and N_p = 7 give n = 100 (a 1 s
    horizon, not the nominal 70 ms), and the answer changes with the unit of time. The
    Remark's stated purpose is to keep the prediction span at its nominal ``N_p Te``, so
    this function implements that:

    * ``rule="cumulative"`` (default): the smallest n with ``Te Σ_{s<n} α_s ≥ N_p Te``,
      i.e. ``Σ_{s<n} α_s ≥ N_p`` — the prediction covers the nominal horizon in
      (virtual = absolute prediction) time, stage by stage;
    * ``rule="mean"``: the Remark's formula with its sum read as a mean, ``n ᾱ ≥ N_p`` with
      ``ᾱ = (1/N_p) Σ_{s<N_p} α_s``, i.e. ``n = ⌈N_p / ᾱ⌉``.

    Both coincide for a constant α (``n = ⌈N_p / α⌉``) and both give ``n = N_p`` at α ≡ 1.
    The α are those of the previous solution (the horizon must be fixed before solving);
    a sequence shorter than needed is extended by its last value.

    Parameters
    ----------
    alpha : float or ndarray (m,)
        Speed factors of the (previous) prediction, > 0.
    Np : int
        Nominal horizon N_p, >= 1.
    n_max : int, optional
        Largest horizon returned (the QP is sized for it); default ``ceil(N_p / min α)``.
    n_min : int
        Smallest horizon returned, >= 1.
    rule : {"cumulative", "mean"}
        Reading of the Remark, see above.

    Returns
    -------
    int
        The adapted horizon, in ``[n_min, n_max]``.
    """
    if isinstance(Np, bool) or not isinstance(Np, (int, np.integer)) or Np < 1:
        raise ScenarioError(f"Np: expected an integer >= 1, got {Np!r}")
    if isinstance(n_min, bool) or not isinstance(n_min, (int, np.integer)) or n_min < 1:
        raise ScenarioError(f"n_min: expected an integer >= 1, got {n_min!r}")
    if rule not in _RULES:
        raise ScenarioError(f"rule: expected one of {_RULES}, got {rule!r}")
    a = np.atleast_1d(np.asarray(alpha, float))
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ScenarioError(f"alpha: expected finite values > 0, got {alpha!r}")
    Np = int(Np)
    if n_max is None:
        n_max = max(int(math.ceil(Np / float(a.min()) - 1e-9)), int(n_min))
    if isinstance(n_max, bool) or not isinstance(n_max, (int, np.integer)) or n_max < n_min:
        raise ScenarioError(f"n_max: expected an integer >= n_min = {n_min}, got {n_max!r}")
    eps = 1e-9 * Np
    if rule == "mean":
        ext = a[:Np] if a.size >= Np else np.concatenate([a, np.full(Np - a.size, a[-1])])
        n = int(math.ceil(Np / float(ext.mean()) - eps))
    else:
        m = int(n_max)
        ext = a[:m] if a.size >= m else np.concatenate([a, np.full(m - a.size, a[-1])])
        cs = np.cumsum(ext)
        k = int(np.searchsorted(cs, Np - eps))   # first index with cs >= Np (minus rounding)
        n = k + 1 if k < m else m
    return int(min(max(n, int(n_min)), int(n_max)))
