"""How far and how long the robot takes to stop from a speed: per-robot stopping models.

SI units: speeds (m/s), stopping time T_s (s), stopping distance S_s (m). `time_s` and
`distance_m` are those of a point moving at the speed given; as the robot stops along
its path (the speed slider and UR's protective stops scale path time), every point halts
at the same moment, so the robot's T_s is that of its fastest point and a slower point
covers the share (its speed / the fastest speed) of the fastest point's distance.
`max_speed` inverts the ISO/TS 15066 law for one point that stops on its own: the largest
v with v_h (t_r + T_s(v)) + v t_r + S_s(v) + c + z_d + z_r <= separation. `max_fraction`
inverts it for a robot scaled by a fraction f: the largest f with
v_h (t_r + T_s(f P)) + f u t_r + (u / P) S_s(f P) + c + z_d + z_r <= separation, where u is
the point's unscaled speed toward the person and P the robot's unscaled fastest-point speed.
All functions work elementwise on arrays.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safety.ssm import max_robot_speed

F64 = NDArray[np.float64]

_TINY = 1e-9  # m/s: speeds below this count as standing still
_BISECTIONS = 40  # fraction resolution 2^-40


def _f(x: ArrayLike) -> F64:
    return np.asarray(x, dtype=np.float64)


class StoppingModel(ABC):
    """Stopping time and distance as functions of speed, and the law's inverse."""

    @abstractmethod
    def time_s(self, v_m_s: ArrayLike) -> F64:
        """Stopping time T_s (s) from speed v (m/s)."""

    @abstractmethod
    def distance_m(self, v_m_s: ArrayLike) -> F64:
        """Stopping distance S_s (m) from speed v (m/s)."""

    @abstractmethod
    def max_speed(
        self, *, separation: ArrayLike, v_h: ArrayLike, t_r: ArrayLike, c: ArrayLike,
        z_d: ArrayLike = 0.0, z_r: ArrayLike = 0.0,
    ) -> F64:
        """The largest speed (m/s, >= 0) keeping S_p <= separation (m)."""

    def max_fraction(
        self, *, separation: ArrayLike, v_h: ArrayLike, t_r: ArrayLike, c: ArrayLike,
        z_d: ArrayLike, z_r: ArrayLike, point_speed: ArrayLike, peak_speed: ArrayLike,
    ) -> F64:
        """The largest speed factor f in [0, 1] keeping S_p <= separation (m) when the
        whole robot stops along its path: `point_speed` u (m/s, > 0) is the unscaled speed
        of the point toward the person, `peak_speed` P (m/s) the robot's unscaled fastest
        point (u <= P). Default: bisection on f (the law is monotone in f)."""
        sep, u = _f(separation), _f(point_speed)
        share = np.clip(u / np.maximum(_f(peak_speed), _TINY), 0.0, 1.0)
        peak = np.maximum(_f(peak_speed), u)
        rest = sep - _f(v_h) * _f(t_r) - _f(c) - _f(z_d) - _f(z_r)

        def excess(f: F64) -> F64:
            w = f * peak
            out: F64 = (_f(v_h) * self.time_s(w) + f * u * _f(t_r)
                        + share * self.distance_m(w) - rest)
            return out

        shape = np.broadcast_shapes(sep.shape, u.shape, rest.shape, share.shape)
        lo, hi = np.zeros(shape), np.ones(shape)
        full = excess(hi) <= 0.0
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            ok = excess(mid) <= 0.0
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        out: F64 = np.where(full, 1.0, np.where(rest > 0.0, lo, 0.0))
        return out


@dataclass(frozen=True)
class ConstantDeceleration(StoppingModel):
    """T_s = v / a, S_s = v^2 / (2a) for a constant deceleration a (m/s^2, > 0)."""

    deceleration_m_s2: float

    def __post_init__(self) -> None:
        if not self.deceleration_m_s2 > 0.0:
            raise ValueError(
                f"stopping deceleration must be > 0 m/s^2, got {self.deceleration_m_s2!r}")

    def time_s(self, v_m_s: ArrayLike) -> F64:
        out: F64 = np.maximum(_f(v_m_s), 0.0) / self.deceleration_m_s2
        return out

    def distance_m(self, v_m_s: ArrayLike) -> F64:
        v = np.maximum(_f(v_m_s), 0.0)
        out: F64 = v * v / (2.0 * self.deceleration_m_s2)
        return out

    def max_speed(
        self, *, separation: ArrayLike, v_h: ArrayLike, t_r: ArrayLike, c: ArrayLike,
        z_d: ArrayLike = 0.0, z_r: ArrayLike = 0.0,
    ) -> F64:
        return max_robot_speed(separation=separation, v_h=v_h, t_r=t_r,
                               a_stop=self.deceleration_m_s2, c=c, z_d=z_d, z_r=z_r)

    def max_fraction(
        self, *, separation: ArrayLike, v_h: ArrayLike, t_r: ArrayLike, c: ArrayLike,
        z_d: ArrayLike, z_r: ArrayLike, point_speed: ArrayLike, peak_speed: ArrayLike,
    ) -> F64:
        """Closed form: the point decelerates at a u / P (it stops when the fastest point
        does), so v_max = max_robot_speed(a_stop = a u / P) and f = v_max / u."""
        u = np.maximum(_f(point_speed), _TINY)
        share = np.clip(u / np.maximum(_f(peak_speed), u), _TINY, 1.0)
        v = max_robot_speed(separation=separation, v_h=v_h, t_r=t_r,
                            a_stop=self.deceleration_m_s2 * share, c=c, z_d=z_d, z_r=z_r)
        out: F64 = np.clip(v / u, 0.0, 1.0)
        return out


@dataclass(frozen=True)
class StoppingTable(StoppingModel):
    """Measured stopping time and distance at increasing speeds (as UR publishes them per
    joint, extension and payload), interpolated conservatively.

    The table is first made non-decreasing (running maximum), so a faster speed never gets
    a smaller value than a slower table entry. Between entries, `interpolation="step"`
    (default) uses the entry at the next higher speed, so a value is never below the table
    at or above the speed asked; `"linear"` interpolates between entries. Below the first
    entry the first entry's values apply; above the last, T_s grows linearly and S_s
    quadratically with speed (constant-deceleration extrapolation from the last entry).

    Raises ValueError for fewer than two entries, speeds not strictly increasing and > 0,
    negative values, or lengths that differ.
    """

    speeds_m_s: tuple[float, ...]
    times_s: tuple[float, ...]
    distances_m: tuple[float, ...]
    interpolation: Literal["step", "linear"] = "step"

    def __post_init__(self) -> None:
        v, t, s = self.speeds_m_s, self.times_s, self.distances_m
        if not len(v) == len(t) == len(s) or len(v) < 2:
            raise ValueError(
                "stopping table: speeds_m_s, times_s and distances_m need the same length "
                f">= 2, got {len(v)}, {len(t)}, {len(s)}")
        if v[0] <= 0.0 or any(b <= a for a, b in itertools.pairwise(v)):
            raise ValueError(
                f"stopping table: speeds_m_s must be > 0 and strictly increasing, got {v}")
        if min(t) < 0.0 or min(s) < 0.0:
            raise ValueError(f"stopping table: times and distances must be >= 0, got {t}, {s}")
        if self.interpolation not in ("step", "linear"):
            raise ValueError(
                f"stopping table: interpolation must be 'step' or 'linear', "
                f"got {self.interpolation!r}")

    @property
    def _v(self) -> F64:
        return np.asarray(self.speeds_m_s, dtype=np.float64)

    @property
    def _t(self) -> F64:
        return np.maximum.accumulate(np.asarray(self.times_s, dtype=np.float64))

    @property
    def _s(self) -> F64:
        return np.maximum.accumulate(np.asarray(self.distances_m, dtype=np.float64))

    def _lookup(self, v_m_s: ArrayLike, vals: F64, power: int) -> F64:
        v = np.maximum(_f(v_m_s), 0.0)
        knots = self._v
        if self.interpolation == "step":
            idx = np.minimum(np.searchsorted(knots, v, side="left"), len(knots) - 1)
            inside = vals[idx]
        else:
            inside = np.interp(v, knots, vals)
        beyond = vals[-1] * (v / knots[-1]) ** power
        out: F64 = np.where(v > knots[-1], beyond, inside)
        return out

    def time_s(self, v_m_s: ArrayLike) -> F64:
        return self._lookup(v_m_s, self._t, 1)

    def distance_m(self, v_m_s: ArrayLike) -> F64:
        return self._lookup(v_m_s, self._s, 2)

    def max_speed(
        self, *, separation: ArrayLike, v_h: ArrayLike, t_r: ArrayLike, c: ArrayLike,
        z_d: ArrayLike = 0.0, z_r: ArrayLike = 0.0,
    ) -> F64:
        vh = np.atleast_1d(_f(v_h))
        tr = np.atleast_1d(_f(t_r))
        shape = np.broadcast_shapes(np.shape(separation), np.shape(v_h), np.shape(t_r),
                                    np.shape(c), np.shape(z_d), np.shape(z_r))
        budget = np.atleast_1d(_f(separation) - _f(v_h) * _f(t_r) - _f(c) - _f(z_d) - _f(z_r))
        budget, vh, tr = np.broadcast_arrays(budget, vh, tr)
        budget, vh, tr = budget.ravel(), vh.ravel(), tr.ravel()
        kv, kt, ks = self._v, self._t, self._s
        # g(v) = v_h T_s(v) + v t_r + S_s(v): non-decreasing; the answer is sup{g <= budget}.
        g_knots = vh[:, None] * kt[None, :] + kv[None, :] * tr[:, None] + ks[None, :]
        # Beyond the last entry: alpha v^2 + beta v = budget.
        alpha = ks[-1] / kv[-1] ** 2
        beta = vh * kt[-1] / kv[-1] + tr
        den = beta + np.sqrt(beta * beta + 4.0 * alpha * np.maximum(budget, 0.0))
        root = 2.0 * np.maximum(budget, 0.0) / np.where(den > 0.0, den, 1.0)
        if self.interpolation == "step":
            # On (v_{k-1}, v_k]: g = v_h T_k + v t_r + S_k, feasible v <= (budget - ...) / t_r.
            rest = budget[:, None] - vh[:, None] * kt[None, :] - ks[None, :]
            safe_tr = np.where(tr > 0.0, tr, 1.0)[:, None]
            with np.errstate(over="ignore"):  # a tiny t_r: +-inf is the right limit
                ratio = rest / safe_tr
            lim = np.where(tr[:, None] > 0.0, ratio, np.where(rest >= 0, np.inf, -1.0))
            cand = np.minimum(kv[None, :], lim)
            lower = np.concatenate([[0.0], kv[:-1]])[None, :]
            ok = (cand > lower) | ((lower == 0.0) & (cand >= 0.0))
            inside = np.max(np.where(ok, cand, 0.0), axis=1)
        else:
            # Below the first entry T_0, S_0 apply: a knot at v = 0 with g = v_h T_0 + S_0.
            g0 = vh * kt[0] + ks[0]
            gk = np.column_stack([g0, g_knots])
            vk = np.concatenate([[0.0], kv])
            n = np.sum(gk <= budget[:, None], axis=1)  # prefix length (g is monotone)
            lo = np.clip(n - 1, 0, len(vk) - 2)
            rows = np.arange(len(budget))
            g_lo, g_hi = gk[rows, lo], gk[rows, lo + 1]
            span = np.where(g_hi > g_lo, g_hi - g_lo, 1.0)
            inside = vk[lo] + (budget - g_lo) / span * (vk[lo + 1] - vk[lo])
            inside = np.where(n == 0, 0.0, inside)
        out = np.where(g_knots[:, -1] <= budget, np.maximum(root, kv[-1]), inside)
        out = np.maximum(out, 0.0)
        result: F64 = out.reshape(shape)
        return result
