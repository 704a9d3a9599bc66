"""The reference of the MPC modes: fast sampling of the flat trajectory and its wind-feasible timing.

:class:`ReferenceSampler` tabulates the flat flags once and applies the wind-aware flat
maps ((8.36)–(8.37) with the air-relative velocity ``ż − w``, as in (8.35)) at any virtual
times; :class:`WindTiming` re-times the reference so that its airspeed stays within the
limits under the estimated wind.
"""

from __future__ import annotations

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.control.mpc.discretize import WIND_DIM, air_relative_reference
from flatmpc.models.uav3dof import is_builtin_uav, wind_flat_maps
from flatmpc.settings.controller import ControllerSettings
from flatmpc.planning.trajectory import Trajectory

__all__ = ["ReferenceSampler", "WindTiming", "controller_sampler", "retime_flags"]

class ReferenceSampler:
    """Flat flags of a trajectory tabulated on a uniform grid, for fast reference look-ups.

    The flags ``z, ż, z̈`` are tabulated once at spacing ``h`` over ``[t0, tf + extra]``;
    past ``tf`` the reference continues in a straight line at the final velocity (so a
    horizon that runs over the end still sees a flyable reference), before ``t0`` it is
    held at the start. :meth:`reference` interpolates the flags linearly (error
    ``≈ h² |z⁽³⁾| / 8``) and applies the wind-aware flat maps
    (:func:`~flatmpc.control.mpc.discretize.air_relative_reference`).

    Parameters
    ----------
    trajectory : Trajectory
    h : float
        Grid spacing [s], > 0.
    extra : float
        Time tabulated past the end [s], >= 0.
    """

    def __init__(self, trajectory: Trajectory, h: float, extra: float = 0.0) -> None:
        if not np.isfinite(h) or h <= 0:
            raise ScenarioError(f"h: expected a finite grid spacing > 0 s, got {h!r}")
        if not np.isfinite(extra) or extra < 0:
            raise ScenarioError(f"extra: expected a finite time >= 0 s, got {extra!r}")
        self.trajectory = trajectory
        self.system = trajectory.system
        self.h = float(h)
        self.t0 = trajectory.t0
        n = int(np.ceil((trajectory.tf + extra - self.t0) / self.h)) + 2
        tg = self.t0 + self.h * np.arange(n)
        q = self.system.q
        inside = np.minimum(tg, trajectory.tf)
        fl = trajectory.flags(inside, q)
        past = tg > trajectory.tf
        if np.any(past):
            dt = (tg[past] - trajectory.tf)[:, None]
            fl[0, past] = fl[0, past] + dt * fl[1, past]
            fl[2:, past] = 0.0
        self._flags = fl
        q1, nz = fl.shape[0], fl.shape[2]
        self._F = np.ascontiguousarray(np.transpose(fl, (1, 0, 2)).reshape(n, q1 * nz))
        self._shape = (q1, nz)
        xs = trajectory.state(inside)
        self._branch = xs
        self.n = n
        self._fast = is_builtin_uav(self.system) and fl.shape[0] == 3
        self._psi = np.ascontiguousarray(xs[:, 2])
        self._inv_h = 1.0 / self.h
        self._g = float(getattr(self.system, "g", 9.81))

    def flags(self, t: np.ndarray) -> np.ndarray:
        """Interpolated flags ``(q + 1, m, n_z)`` at times ``t (m,)``."""
        s = np.maximum((np.asarray(t, float) - self.t0) / self.h, 0.0)
        i = np.minimum(s.astype(np.intp), self.n - 2)
        w = np.minimum(s - i, 1.0)[:, None]
        F = self._F
        a = F[i]
        a += (F[i + 1] - a) * w
        return a.reshape(-1, *self._shape).transpose(1, 0, 2)

    def reference(self, t: np.ndarray, wind: np.ndarray | None = None,
                  rate: np.ndarray | None = None,
                  rate_slope: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(x_ref (m, n_x), u_ref (m, n_u))`` at virtual times ``t (m,)`` under ``wind``.

        Parameters
        ----------
        t : ndarray (m,)
            Virtual times ``τ`` of the reference.
        wind : ndarray (2,), optional
            Steady wind for the wind-aware maps.
        rate, rate_slope : ndarray (m,), optional
            For a re-timed reference ``z(τ(t))``: ``σ = dτ/dt`` and ``dσ/dτ`` at each
            ``τ``; the flags become ``ż σ`` and ``z̈ σ² + ż σ dσ/dτ`` (needs ``q <= 2``).
        """
        t = np.asarray(t, float)
        if self._fast:
            return self._uav_reference(t, wind, rate, rate_slope)
        i = np.minimum(np.maximum(((t - self.t0) / self.h + 0.5).astype(int), 0), self.n - 1)
        fl = self.flags(t)
        if rate is not None:
            fl = retime_flags(fl, rate, rate_slope)
        return air_relative_reference(self.system, fl, wind, self._branch[i])

    def _uav_reference(self, t: np.ndarray, wind: np.ndarray | None, rate: np.ndarray | None,
                       rate_slope: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`reference` for the built-in UAV in closed form (same result, fewer calls)."""
        s = (t - self.t0) * self._inv_h
        np.maximum(s, 0.0, out=s)
        i = np.minimum(s.astype(np.intp), self.n - 2)
        w = np.minimum(s - i, 1.0)[:, None]
        F = self._F
        a = F[i]
        a += (F[i + 1] - a) * w                      # columns: z, ż, z̈ (2 each)
        vx, vy = a[:, 2], a[:, 3]
        ax, ay = a[:, 4], a[:, 5]
        if rate is not None:
            sg = rate
            ax = ax * (sg * sg)
            ay = ay * (sg * sg)
            if rate_slope is not None:
                k = sg * rate_slope
                ax += vx * k
                ay += vy * k
            vx = vx * sg
            vy = vy * sg
        if wind is not None:
            vx = vx - wind[0]
            vy = vy - wind[1]
        ib = np.minimum(i + (w[:, 0] >= 0.5), self.n - 1)
        return wind_flat_maps(a[:, 0], a[:, 1], vx, vy, ax, ay, self._psi[ib], self._g)


def retime_flags(flags: np.ndarray, rate: np.ndarray, rate_slope: np.ndarray | None) -> np.ndarray:
    """Flags of ``z(τ(t))`` from those of ``z(τ)``, ``σ = dτ/dt``, ``σ' = dσ/dτ`` (orders <= 2)."""
    if flags.shape[0] > 3:
        raise ScenarioError(f"flags: re-timing supports derivatives up to order 2, got {flags.shape[0] - 1}")
    out = flags.copy()
    sg = np.asarray(rate, float)[:, None]
    out[1] = flags[1] * sg
    if flags.shape[0] > 2:
        sl = 0.0 if rate_slope is None else np.asarray(rate_slope, float)[:, None]
        out[2] = flags[2] * sg * sg + flags[1] * sg * sl
    return out


def controller_sampler(trajectory: Trajectory, settings: ControllerSettings) -> ReferenceSampler:
    """The :class:`ReferenceSampler` the MPC controllers use: grid ``min(Te, dt_pred, 0.05)``,
    tabulated 60 s past the end plus one horizon."""
    h = np.asarray(settings.stage_dts, float)
    return ReferenceSampler(trajectory, min(float(settings.Te), float(h.min()), 0.05),
                            extra=float(h.sum()) + 60.0)


class WindTiming:
    """Wind-feasible re-timing of the reference: the same path, flown at ``dτ/dt = σ(τ)``.

    Under a wind ``w`` the airspeed needed to fly the reference's ground velocity ``ż`` is
    ``V_w = |ż − w|``; it can exceed the airspeed limit (the paper reference flies at
    24–25 m/s; 5 m/s from the east needs up to 29.5 m/s) and change faster than the
    airspeed-rate limit (turning through the wind at constant ground speed needs
    ``|w| Ψ̇ ≈ 1 m/s²``). The re-timed reference flies an airspeed profile ``V(τ)``:

    * the target is ``clip(V_w, v_min, V_cap)`` with ``V_cap = max(v_max (1 − m), max|ż|)``
      (never stricter than the nominal reference itself);
    * ``V`` is the largest function below the target whose rate is at most
      ``a = max(share · a_max, max|d|ż|/dt|)`` (closed form: two ``minimum.accumulate``
      passes), so it slows down *before* a turn into a tailwind instead of braking
      harder than the aircraft can;
    * ``σ = g(V)/|ż|`` with ``g(V) = θ·w + sqrt((θ·w)² − |w|² + V²)`` the ground speed
      along ``θ = ż/|ż|`` at airspeed ``V``.

    ``σ <= 1`` wherever the target is the nominal ``V_w``; without wind ``σ ≡ 1`` (the
    nominal timing). ``t(τ) = ∫ dτ/σ`` is tabulated for the horizon.

    Parameters
    ----------
    sampler : ReferenceSampler
        Grid of the reference (σ is tabulated on it).
    limits : Limits
    margin : float
        Fraction ``m`` of the maximum airspeed kept in reserve, in [0, 0.5).
    share : float
        Fraction of the airspeed-rate limit given to the re-timed reference, in (0, 1].
    """

    def __init__(self, sampler: ReferenceSampler, limits: Limits, margin: float = 0.02,
                 share: float = 0.8) -> None:
        if not 0 <= margin < 0.5:
            raise ScenarioError(f"margin: expected a fraction in [0, 0.5), got {margin!r}")
        if not 0 < share <= 1:
            raise ScenarioError(f"share: expected a fraction in (0, 1], got {share!r}")
        self.sampler = sampler
        self.limits = limits
        self.margin = float(margin)
        self.share = float(share)
        fl = sampler._flags
        self._tau = sampler.t0 + sampler.h * np.arange(sampler.n)
        sp = np.hypot(fl[1, :, 0], fl[1, :, 1])
        self._speed = np.maximum(sp, 1e-6)
        self._dir = fl[1] / self._speed[:, None]
        inside = self._tau <= sampler.trajectory.tf
        self._v_cap = max(limits.airspeed_max * (1.0 - self.margin), float(sp[inside].max()))
        acc = np.abs(np.gradient(sp, sampler.h))[inside]
        self._accel = max(self.share * limits.airspeed_rate, float(acc.max()))
        self.update(np.zeros(WIND_DIM))

    def update(self, wind: np.ndarray) -> None:
        """Recompute σ(τ), dσ/dτ and t(τ) for a new wind (vectorised)."""
        w = np.asarray(wind, float)
        self.wind = w.copy()
        h = self.sampler.h
        lim = self.limits
        tw = self._dir @ w
        ww = float(w @ w)
        va = np.hypot(self._dir[:, 0] * self._speed - w[0], self._dir[:, 1] * self._speed - w[1])
        target = np.clip(va, lim.airspeed_min, self._v_cap)
        # the envelope's slope per grid step (dτ = h; dt = h/σ, σ <= σ_max)
        sig_max = float(np.max((tw + np.sqrt(np.maximum(tw * tw - ww + target ** 2, 0.0))) / self._speed))
        step = self._accel * h / max(1.0, sig_max)
        i = np.arange(target.size) * step
        fwd = i + np.minimum.accumulate(target - i)
        bwd = -i + np.minimum.accumulate((target + i)[::-1])[::-1]
        V = np.minimum(fwd, bwd)
        g = tw + np.sqrt(np.maximum(tw * tw - ww + V * V, 0.0))
        sig = np.maximum(g / self._speed, 1e-3)
        self.airspeed = V
        self.sigma = sig
        self.sigma_slope = np.gradient(sig, h)
        self._t = np.concatenate([[0.0], np.cumsum(h * 0.5 * (1.0 / sig[1:] + 1.0 / sig[:-1]))])

    def rate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(σ, dσ/dτ)`` at virtual times ``tau``."""
        return (np.interp(tau, self._tau, self.sigma), np.interp(tau, self._tau, self.sigma_slope))

    def advance(self, tau: float, dt: np.ndarray | float) -> np.ndarray:
        """Virtual time(s) reached ``dt`` (real time) after ``tau``."""
        t = np.interp(tau, self._tau, self._t)
        return np.interp(t + np.asarray(dt, float), self._t, self._tau)

