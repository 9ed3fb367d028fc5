"""Input shapers: impulse sequences that cancel the residual vibration of lightly damped modes
(docs/formulation.md §F10).

A shaper is a sequence of impulses (A_i, t_i) with ΣA_i = 1 and t_1 = 0.  A command convolved
with it moves the same distance, later by the shaper's duration t_N, and excites a mode of
frequency ω and damping ratio ζ with the fraction V(ω, ζ) of the vibration the unshaped command
leaves (eq. F10.1).  ZV, ZVD and ZVDD (Singer & Seering, ASME J. Dyn. Syst. Meas. Control 112,
1990) put V and its first zero, one or two frequency derivatives to zero at the design
frequency; EI (Singhose, Seering & Singer, 1994) allows V = V_tol there and puts two zeros
around it, which widens the band where V stays small.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, least_squares

from ..core.errors import ModelInputError
from ..core.validation import nonnegative, one_of, positive

#: the shapers :func:`shaper` builds
KINDS = ("zv", "zvd", "zvdd", "ei")


def residual_vibration(amplitudes, times, omega, zeta=0.0):
    """Residual vibration V(ω, ζ) of an impulse sequence (eq. F10.1): the mode's amplitude after
    the last impulse relative to that of one unit impulse given at that instant.

    Parameters
    ----------
    amplitudes, times : array_like
        The impulses A_i and their times t_i (s).
    omega : float or array_like
        Undamped natural frequency of the mode (rad/s), > 0.
    zeta : float, optional
        Damping ratio of the mode, 0 <= ζ < 1.

    Returns
    -------
    float or ndarray
        V, same shape as ``omega``: 0 means no residual vibration, 1 that of a single impulse.
    """
    A = np.asarray(amplitudes, float)[:, None]
    t = np.asarray(times, float)[:, None]
    w = np.atleast_1d(np.asarray(omega, float))[None, :]
    wd = w * math.sqrt(1.0 - zeta ** 2)
    decay = np.exp(-zeta * w * (t[-1] - t))   # the impulses' responses measured at t_N
    C = np.sum(A * decay * np.cos(wd * t), axis=0)
    S = np.sum(A * decay * np.sin(wd * t), axis=0)
    V = np.hypot(C, S)
    return V.reshape(np.shape(omega)) if np.ndim(omega) else float(V[0])


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence: amplitudes summing to 1 at increasing times from 0.

    Attributes
    ----------
    kind : str
        ``'zv'``, ``'zvd'``, ``'zvdd'``, ``'ei'`` or a '*'-joined product of them (multi-mode).
    amplitudes : ndarray
        Impulse amplitudes A_i (sum 1, all > 0 for the shapers built here).
    times : ndarray
        Impulse times t_i (s), t_1 = 0, increasing.
    frequencies : tuple of float
        Design frequencies (rad/s), one per shaped mode.
    dampings : tuple of float
        Design damping ratios, one per shaped mode.
    """

    kind: str
    amplitudes: np.ndarray
    times: np.ndarray
    frequencies: tuple
    dampings: tuple

    @property
    def duration(self) -> float:
        """Time of the last impulse (s): what shaping adds to a move's duration."""
        return float(self.times[-1])

    def residual_vibration(self, omega, zeta=None):
        """V(ω, ζ) of this shaper (eq. F10.1).

        Parameters
        ----------
        omega : float or array_like
            Natural frequency of the mode (rad/s).
        zeta : float, optional
            Damping ratio; default the first design damping.

        Returns
        -------
        float or ndarray
        """
        z = self.dampings[0] if zeta is None else zeta
        return residual_vibration(self.amplitudes, self.times, omega, z)

    def insensitivity(self, vtol=0.05, zeta=None, mode=0):
        """Width of the frequency band around a design frequency where V <= ``vtol``, divided by
        that frequency (the shaper's insensitivity I(V_tol)).

        Parameters
        ----------
        vtol : float, optional
            Tolerable residual vibration (fraction).
        zeta : float, optional
            Damping ratio; default the design damping of ``mode``.
        mode : int, optional
            Which design frequency.

        Returns
        -------
        float
            (ω_hi − ω_lo)/ω_m of the connected band containing ω_m.
        """
        wm = self.frequencies[mode]
        z = self.dampings[mode] if zeta is None else zeta
        tol = vtol * (1 + 1e-9)   # EI touches vtol at its design frequency
        V = lambda r: self.residual_vibration(r * wm, z) - tol
        if V(1.0) > 0:
            return 0.0
        r = np.linspace(0.0, 4.0, 40001)[1:]
        bad = np.nonzero(self.residual_vibration(r * wm, z) > tol)[0]
        below, above = r[bad[r[bad] < 1.0]], r[bad[r[bad] > 1.0]]
        # the band's edges: the first grid point beyond each side, refined by bisection
        lo = brentq(V, below[-1], below[-1] + r[0], xtol=1e-13) if below.size else 0.0
        hi = brentq(V, above[0] - r[0], above[0], xtol=1e-13) if above.size else np.inf
        return float(hi - lo)

    def convolve(self, other: "Shaper") -> "Shaper":
        """The shaper that applies this one and then ``other`` (multi-mode shaping).

        Parameters
        ----------
        other : Shaper
            The second shaper.

        Returns
        -------
        Shaper
            Impulses A_i B_j at t_i + s_j, equal times merged.
        """
        A = np.outer(self.amplitudes, other.amplitudes).ravel()
        t = np.add.outer(self.times, other.times).ravel()
        order = np.argsort(t, kind="stable")
        A, t = A[order], t[order]
        keep_t, keep_A = [t[0]], [A[0]]
        for ti, Ai in zip(t[1:], A[1:]):
            if abs(ti - keep_t[-1]) <= 1e-12 * max(1.0, abs(ti)):
                keep_A[-1] += Ai
            else:
                keep_t.append(ti)
                keep_A.append(Ai)
        return Shaper(f"{self.kind}*{other.kind}", np.array(keep_A), np.array(keep_t),
                      self.frequencies + other.frequencies, self.dampings + other.dampings)

    def apply(self, t, values, t_out=None):
        """Shape a sampled command: u_s(t) = Σ A_i u(t − t_i) (eq. F10.2).

        Parameters
        ----------
        t : array_like (n,)
            Increasing sample times of the command (s).
        values : array_like (n,) or (n, m)
            The command; it is held at its first value before t[0] and its last after t[-1].
        t_out : array_like, optional
            Where to evaluate the shaped command; default ``t`` extended by the shaper's
            duration on the same spacing as the last interval.

        Returns
        -------
        t_out : ndarray
        shaped : ndarray (len(t_out),) or (len(t_out), m)
        """
        t = np.asarray(t, float)
        u = np.asarray(values, float)
        if t_out is None:
            dt = t[-1] - t[-2] if t.size > 1 else self.duration or 1.0
            extra = np.arange(1, math.ceil(self.duration / dt - 1e-9) + 1) * dt + t[-1]
            t_out = np.concatenate([t, extra])
        t_out = np.asarray(t_out, float)
        cols = u.reshape(t.size, -1)
        out = np.zeros((t_out.size, cols.shape[1]))
        for A, ti in zip(self.amplitudes, self.times):
            for j in range(cols.shape[1]):
                out[:, j] += A * np.interp(t_out - ti, t, cols[:, j])
        return t_out, out.reshape((t_out.size,) + u.shape[1:])


def _zv_family(order, omega, zeta):
    """ZV (order 0), ZVD (1), ZVDD (2): binomial amplitudes in K, half-period spacing (F10.3)."""
    K = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))
    n = order + 1
    A = np.array([math.comb(n, i) * K ** i for i in range(n + 1)])
    half = math.pi / (omega * math.sqrt(1.0 - zeta ** 2))
    return A / A.sum(), half * np.arange(n + 1)


def _ei(omega, zeta, vtol):
    """Three-impulse EI shaper (F10.4): closed form at ζ = 0; for ζ > 0 the same conditions
    (ΣA = 1, V(ω) = V_tol, ∂V/∂ω(ω) = 0, V = 0 at one frequency below and one above ω) solved
    by least squares, continued from the undamped solution."""
    T = 2 * math.pi / omega
    A0 = np.array([(1 + vtol) / 4, (1 - vtol) / 2, (1 + vtol) / 4])
    t0 = np.array([0.0, T / 2, T])
    if zeta == 0.0:
        return A0, t0
    c = -(1 - vtol) / (1 + vtol)   # undamped zeros: cos(π ω/ω_m) = c
    r_lo = math.acos(c) / math.pi
    z0 = np.array([A0[0], A0[1], t0[1] / T, t0[2] / T, r_lo, 2 - r_lo])

    def phasor(A, t, w, z):
        wd = w * math.sqrt(1 - z ** 2)
        e = np.exp(-z * w * (t[-1] - t))
        return np.sum(A * e * np.cos(wd * t)), np.sum(A * e * np.sin(wd * t))

    def conditions(p, z):
        A = np.array([p[0], p[1], 1 - p[0] - p[1]])
        t = np.array([0.0, p[2] * T, p[3] * T])
        V = lambda w: math.hypot(*phasor(A, t, w, z))
        h = 1e-6 * omega
        res = [V(omega) - vtol, (V(omega + h) - V(omega - h)) / (2 * h) * omega]
        for r in (p[4], p[5]):
            res.extend(phasor(A, t, r * omega, z))
        return np.array(res)

    p = z0
    for z in np.linspace(0, zeta, max(2, int(math.ceil(zeta / 0.02)) + 1))[1:]:
        sol = least_squares(conditions, p, args=(z,), xtol=1e-14, ftol=1e-14, gtol=1e-14)
        p = sol.x
    if np.max(np.abs(conditions(p, zeta))) > 1e-9:
        raise ModelInputError(f"no EI shaper found for damping {zeta:g} and vtol {vtol:g}: "
                              "try a smaller damping ratio or use 'zvd'")
    A = np.array([p[0], p[1], 1 - p[0] - p[1]])
    return A, np.array([0.0, p[2] * T, p[3] * T])


def shaper(kind, frequency, damping=0.0, vtol=0.05) -> Shaper:
    """Build an input shaper for one mode, or the product of one shaper per mode.

    Parameters
    ----------
    kind : {'zv', 'zvd', 'zvdd', 'ei'}
        ZV: two impulses, half a damped period long; ZVD: three, one period; ZVDD: four, 1.5
        periods; EI: three impulses, about one period, V = ``vtol`` at the design frequency.
    frequency : float or sequence of float
        Undamped natural frequency of the mode (rad/s); several: one shaper per mode,
        convolved (multi-mode shaping).
    damping : float or sequence of float, optional
        Damping ratio of each mode, 0 <= ζ < 1 (for EI, ζ <= 0.3).
    vtol : float, optional
        EI only: residual vibration tolerated at the design frequency (0 < vtol < 1).

    Returns
    -------
    Shaper

    Raises
    ------
    ModelInputError
        For an unknown kind, a frequency that is not positive, or a damping ratio out of range.
    """
    kind = one_of(str(kind).lower(), "kind", KINDS)
    freqs = np.atleast_1d(np.asarray(frequency, float)).ravel()
    damps = np.broadcast_to(np.atleast_1d(np.asarray(damping, float)).ravel(), freqs.shape)
    if freqs.size == 0:
        raise ModelInputError("frequency: give at least one natural frequency (rad/s)")
    result = None
    for w, z in zip(freqs, damps):
        positive(float(w), "frequency (rad/s)")
        nonnegative(float(z), "damping")
        if z >= (0.3 if kind == "ei" else 1.0):
            raise ModelInputError(f"damping = {z:g} is not allowed: give a damping ratio in "
                                  f"[0, {0.3 if kind == 'ei' else 1:g})")
        if kind == "ei":
            if not 0.0 < vtol < 1.0:
                raise ModelInputError(f"vtol = {vtol!r} is not allowed: give a fraction in (0, 1)")
            A, t = _ei(float(w), float(z), float(vtol))
        else:
            A, t = _zv_family(KINDS.index(kind), float(w), float(z))
        one = Shaper(kind, A, t, (float(w),), (float(z),))
        result = one if result is None else result.convolve(one)
    return result
