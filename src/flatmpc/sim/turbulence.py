"""Dryden gusts in body axes, as a discrete-time state-space process.

The gust components are unit white noise shaped by the Dryden filters (Beard & McLain
§4.4, MIL-F-8785C), at a nominal airspeed ``Va0``::

    H_u(s) = σ_u √(2 Va0 / (π L_u)) / (s + Va0 / L_u)
    H_v(s) = σ_v √(3 Va0 / (π L_v)) (s + Va0 / (√3 L_v)) / (s + Va0 / L_v)²   (H_w alike)

**Noise scaling.** These filters are normalised so that the gust variance is
``σ² = ∫_0^∞ |H(jω)|² dω``, i.e. for a driving noise of unit *one-sided* PSD (in rad/s).
Such a noise has autocorrelation ``π δ(τ)``; sampled and held over a step ``Ts`` it is a
Gaussian sequence of variance ``π / Ts``. (With variance ``1 / Ts`` — unit two-sided
PSD — the gust RMS would come out ``σ / √π ≈ 0.56 σ``.) Each filter is discretised
exactly under that zero-order hold (matrix exponential), so every component's
stationary RMS equals its σ up to ``O(Ts · Va0 / L)``; :meth:`DrydenTurbulence.rms`
gives the exact stationary value of the discrete process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_lyapunov

from flatmpc.errors import ScenarioError

__all__ = ["DrydenCondition", "DRYDEN_TABLE", "DrydenTurbulence", "altitude_band_for",
           "PRESETS", "ALTITUDE_BANDS"]

#: Turbulence intensities accepted by :class:`DrydenTurbulence`.
PRESETS = ("none", "light", "moderate")
#: Altitude bands of the Dryden table.
ALTITUDE_BANDS = ("low", "medium")
#: Altitude [m] below which the low-altitude parameters apply.
LOW_ALTITUDE_CEILING = 300.0


@dataclass(frozen=True)
class DrydenCondition:
    """Dryden parameters of one (altitude band, intensity).

    Attributes
    ----------
    L_u, L_v, L_w : float
        Turbulence scale lengths [m].
    sigma_u, sigma_v, sigma_w : float
        Gust intensities (RMS) [m/s].
    """

    L_u: float
    L_v: float
    L_w: float
    sigma_u: float
    sigma_v: float
    sigma_w: float


_ZERO = DrydenCondition(1.0, 1.0, 1.0, 0.0, 0.0, 0.0)

#: The table of Beard & McLain (low altitude 50 m, medium altitude 600 m).
DRYDEN_TABLE: dict[tuple[str, str], DrydenCondition] = {
    ("low", "light"): DrydenCondition(200.0, 200.0, 50.0, 1.06, 1.06, 0.7),
    ("low", "moderate"): DrydenCondition(200.0, 200.0, 50.0, 2.12, 2.12, 1.4),
    ("medium", "light"): DrydenCondition(533.0, 533.0, 533.0, 1.5, 1.5, 1.5),
    ("medium", "moderate"): DrydenCondition(533.0, 533.0, 533.0, 3.0, 3.0, 3.0),
    ("low", "none"): _ZERO,
    ("medium", "none"): _ZERO,
}


def altitude_band_for(altitude: float) -> str:
    """Dryden altitude band of an altitude [m]: ``"low"`` below 300 m, else ``"medium"``."""
    if not math.isfinite(altitude):
        raise ScenarioError(f"altitude: expected a finite number in m, got {altitude!r}")
    return "low" if altitude < LOW_ALTITUDE_CEILING else "medium"


def _filters(cond: DrydenCondition, va0: float) -> list[tuple[np.ndarray, ...]]:
    """Controllable-canonical (A, B, C) of H_u, H_v, H_w."""
    out = []
    a = va0 / cond.L_u
    out.append((np.array([[-a]]), np.array([[1.0]]),
                np.array([[cond.sigma_u * math.sqrt(2.0 * va0 / (math.pi * cond.L_u))]])))
    for sigma, length in ((cond.sigma_v, cond.L_v), (cond.sigma_w, cond.L_w)):
        a = va0 / length
        k = sigma * math.sqrt(3.0 * va0 / (math.pi * length))
        # k (s + a/√3) / (s² + 2 a s + a²)
        A = np.array([[0.0, 1.0], [-a * a, -2.0 * a]])
        B = np.array([[0.0], [1.0]])
        C = np.array([[k * a / math.sqrt(3.0), k]])
        out.append((A, B, C))
    return out


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n = A.shape[0]
    blk = np.zeros((n + 1, n + 1))
    blk[:n, :n] = A * dt
    blk[:n, n:] = B * dt
    e = expm(blk)
    return e[:n, :n], e[:n, n:]


class DrydenTurbulence:
    """Seeded Dryden gust generator in body axes, stepped at a fixed ``dt``.

    Parameters
    ----------
    preset : {"none", "light", "moderate"}
        Turbulence intensity.
    altitude_band : {"low", "medium"}
        Row of the Dryden table (see :func:`altitude_band_for`).
    airspeed : float
        Nominal airspeed ``Va0`` of the filters [m/s].
    dt : float
        Sample time [s]; the gust is held constant over one step.
    seed : int
        Seed of :func:`numpy.random.default_rng`.
    stationary_start : bool
        Draw the initial filter state from the stationary distribution (default), so
        the gust statistics hold from the first sample; otherwise start from rest.

    Examples
    --------
    >>> turb = DrydenTurbulence("light", "low", airspeed=25.0, dt=0.01, seed=1)
    >>> turb.step().shape
    (3,)
    """

    _BLOCK = 4096

    def __init__(self, preset: str = "none", altitude_band: str = "low", airspeed: float = 25.0,
                 dt: float = 0.01, seed: int = 0, stationary_start: bool = True) -> None:
        if preset not in PRESETS:
            raise ScenarioError(f"preset: expected one of {PRESETS}, got {preset!r}")
        if altitude_band not in ALTITUDE_BANDS:
            raise ScenarioError(f"altitude_band: expected one of {ALTITUDE_BANDS}, "
                                f"got {altitude_band!r}")
        if (isinstance(airspeed, bool) or not isinstance(airspeed, (int, float, np.floating))
                or not math.isfinite(airspeed) or airspeed <= 0.0):
            raise ScenarioError(f"airspeed: expected a finite number > 0 m/s, got {airspeed!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ScenarioError(f"seed: expected an integer, got {seed!r}")
        self.preset = preset
        self.altitude_band = altitude_band
        self.airspeed = float(airspeed)
        self.condition = DRYDEN_TABLE[(altitude_band, preset)]
        self.sigma = np.array([self.condition.sigma_u, self.condition.sigma_v,
                               self.condition.sigma_w])
        self.active = preset != "none"
        self._rng = np.random.default_rng(seed)
        self._filters = _filters(self.condition, self.airspeed)
        self._x = [0.0] * 5                    # u: 1 state, v: 2, w: 2
        self._noise: list[list[float]] = []
        self._k = 0
        self.dt = 0.0
        self.set_dt(dt)
        if self.active and stationary_start:
            pieces = []
            for P in self._stationary_covs():
                lc = np.linalg.cholesky(P)
                pieces.append(lc @ self._rng.standard_normal(P.shape[0]))
            self._x = np.concatenate(pieces).tolist()

    def set_dt(self, dt: float) -> None:
        """Re-discretise for a new sample time ``dt`` [s], keeping the filter state."""
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) \
                or not math.isfinite(dt) or dt <= 0.0:
            raise ScenarioError(f"dt: expected a finite number > 0 s, got {dt!r}")
        self.dt = float(dt)
        self._disc = [_zoh(A, B, self.dt) for A, B, _ in self._filters]
        (au, bu), (av, bv), (aw, bw) = self._disc
        scale = math.sqrt(math.pi / self.dt)   # unit one-sided PSD, see module docstring
        cu, cv, cw = (C for _, _, C in self._filters)
        self._coef = (float(au[0, 0]), float(bu[0, 0]) * scale,
                      *av.ravel().tolist(), *(bv.ravel() * scale).tolist(),
                      *aw.ravel().tolist(), *(bw.ravel() * scale).tolist(),
                      float(cu[0, 0]), *cv.ravel().tolist(), *cw.ravel().tolist())

    def _stationary_covs(self) -> list[np.ndarray]:
        scale2 = math.pi / self.dt
        return [solve_discrete_lyapunov(ad, scale2 * (bd @ bd.T)) for ad, bd in self._disc]

    def rms(self) -> np.ndarray:
        """Exact stationary RMS of the discrete gust ``(u, v, w)`` [m/s], shape (3,)."""
        if not self.active:
            return np.zeros(3)
        return np.array([math.sqrt(float((C @ P @ C.T)[0, 0]))
                         for (_, _, C), P in zip(self._filters, self._stationary_covs())])

    def _next_noise(self) -> list[float]:
        if self._k >= len(self._noise):
            self._noise = self._rng.standard_normal((self._BLOCK, 3)).tolist()
            self._k = 0
        n = self._noise[self._k]
        self._k += 1
        return n

    def step_floats(self) -> tuple[float, float, float]:
        """Advance one sample and return the gust ``(u_g, v_g, w_g)`` [m/s] as floats."""
        if not self.active:
            return 0.0, 0.0, 0.0
        (au, bu, a11, a12, a21, a22, bv1, bv2, w11, w12, w21, w22, bw1, bw2,
         cu, cv1, cv2, cw1, cw2) = self._coef
        nu, nv, nw = self._next_noise()
        xu, xv1, xv2, xw1, xw2 = self._x
        xu = au * xu + bu * nu
        xv1, xv2 = a11 * xv1 + a12 * xv2 + bv1 * nv, a21 * xv1 + a22 * xv2 + bv2 * nv
        xw1, xw2 = w11 * xw1 + w12 * xw2 + bw1 * nw, w21 * xw1 + w22 * xw2 + bw2 * nw
        self._x = [xu, xv1, xv2, xw1, xw2]
        return cu * xu, cv1 * xv1 + cv2 * xv2, cw1 * xw1 + cw2 * xw2

    def step(self) -> np.ndarray:
        """Advance one sample of ``dt`` and return the gust in body axes.

        Returns
        -------
        ndarray, shape (3,)
            ``(u_g, v_g, w_g)`` [m/s].
        """
        return np.array(self.step_floats())

    def sample(self, n: int) -> np.ndarray:
        """``n`` consecutive gust samples, shape (n, 3)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ScenarioError(f"n: expected an integer >= 0, got {n!r}")
        return np.array([self.step_floats() for _ in range(int(n))]).reshape(int(n), 3)
