"""The reactive velocity planner of thesis 2.4.2.

Every step the planner observes filtered shock ``s`` and speed ``v`` and computes the speed that would
have given exactly the tolerated shock ``alpha`` (eq. 2.2, shock being linear in speed)::

    v* = alpha * v / |s|
    v_r = min(limit, v*, v_prev + beta * dt)        (eq. 2.3)

clamped so that it never falls below ``floor`` (5 mph in the thesis). Three states follow: at the
limit; slowed after a shock above alpha; re-accelerating at beta.

Defined behaviour for bad readings: at a speed at or below ``min_speed`` (stopped, creeping or
reversing) or with zero shock the reading says nothing about the road, so v* is +inf (no new
constraint). A NaN shock or speed raises by default (``nan_policy="raise"``); with
``nan_policy="hold"`` the planner holds its previous speed (never accelerates on blind data). When the
limit is below the floor the limit wins: the floor guards against stalling on shock, not against a
lower legal limit. With no limit at all (``speed_limit=inf`` and none per sample) the plan is +inf
until the first shock above alpha: give the road's limit.

:meth:`VelocityPlanner.step` (online, one reading at a time) and :meth:`VelocityPlanner.plan` (a whole
drive, compiled with numba) run the same compiled step function and agree sample for sample.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from sklearn.base import BaseEstimator

from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.io import MPH, G

#: Named parameter sets, SI units (alpha m/s^2, beta m/s^2): the learned pair and the race's rounding.
PRESETS: dict[str, dict[str, float]] = {
    "thesis-learned": {"alpha": 0.27 * G, "beta": 0.909 * MPH},
    "race": {"alpha": 0.25 * G, "beta": 1.0 * MPH},
}

NAN_POLICIES = ("raise", "hold")


@njit(cache=True, nogil=True)
def planner_step(v_prev, shock, speed, limit, dt, alpha, beta, floor, min_speed, hold):
    """One step of eq. 2.3 (SI). ``v_prev`` is the previous recommendation (+inf before the first)."""
    if math.isnan(shock) or math.isnan(speed):
        if not hold:
            return math.nan
        v = v_prev
    else:
        a = abs(shock)
        vstar = alpha * speed / a if (speed > min_speed and a > 0.0) else math.inf
        v = min(vstar, v_prev + beta * dt)
    v = max(v, floor)
    return min(v, limit)


@njit(cache=True, nogil=True)
def _plan(shock, speed, limit, dt, alpha, beta, floor, min_speed, hold, v0, out):
    v = v0
    nl = len(limit)
    nd = len(dt)
    for i in range(len(shock)):
        v = planner_step(v, shock[i], speed[i], limit[i if nl > 1 else 0], dt[i if nd > 1 else 0],
                         alpha, beta, floor, min_speed, hold)
        out[i] = v
    return out


def _as_1d(name: str, x, n: int | None = None) -> np.ndarray:
    arr = np.ascontiguousarray(x, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ParameterError(f"{name} must be 1-D, got shape {arr.shape}")
    if n is not None and len(arr) not in (1, n):
        raise ParameterError(f"{name} has {len(arr)} values for {n} samples")
    return arr


class VelocityPlanner(BaseEstimator):
    """Reactive speed selection (thesis eq. 2.2-2.3). SI units: ``alpha`` (tolerated shock, m/s^2),
    ``beta`` (re-acceleration, m/s^2), ``speed_limit`` (m/s, used where no per-sample limit is given),
    ``floor`` and ``min_speed`` (m/s). Use :meth:`preset` or :meth:`from_thesis_units` for G and mph/s.

    A shock of 0.5 G at 15 m/s, twice the race's alpha of 0.25 G, halves the speed:

    >>> p = VelocityPlanner.preset("race")
    >>> p.plan([0.0, 0.5 * 9.80665], [15.0, 15.0], dt=0.01, limit=20.0).round(3).tolist()
    [20.0, 7.5]
    """

    def __init__(self, *, alpha: float = 0.25 * G, beta: float = 1.0 * MPH, speed_limit: float = math.inf,
                 floor: float = 5.0 * MPH, min_speed: float = 1.0 * MPH, nan_policy: str = "raise"):
        self.alpha = alpha
        self.beta = beta
        self.speed_limit = speed_limit
        self.floor = floor
        self.min_speed = min_speed
        self.nan_policy = nan_policy
        self._validate()
        self.reset()

    @classmethod
    def preset(cls, name: str, **overrides) -> VelocityPlanner:
        """A planner with the thesis's parameters: ``thesis-learned`` (0.27 G, 0.909 mph/s) or ``race``
        (0.25 G, 1 mph/s)."""
        if name not in PRESETS:
            raise ParameterError(f"unknown planner preset {name!r}; presets: {', '.join(PRESETS)}")
        return cls(**{**PRESETS[name], **overrides})

    @classmethod
    def from_thesis_units(cls, alpha_g: float, beta_mph_s: float, **kw) -> VelocityPlanner:
        """Alpha in G and beta in mph/s, as the thesis writes them."""
        return cls(alpha=alpha_g * G, beta=beta_mph_s * MPH, **kw)

    @property
    def alpha_g(self) -> float:
        return self.alpha / G

    @property
    def beta_mph_s(self) -> float:
        return self.beta / MPH

    def _validate(self) -> None:
        for name in ("alpha", "beta", "floor"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a positive finite number, not {v!r}")
        if not (self.speed_limit > 0):
            raise ParameterError(f"speed_limit must be positive (inf for none), not {self.speed_limit!r}")
        if not (math.isfinite(self.min_speed) and self.min_speed >= 0):
            raise ParameterError(f"min_speed must be >= 0, not {self.min_speed!r}")
        if self.nan_policy not in NAN_POLICIES:
            raise ParameterError(f"nan_policy must be one of {NAN_POLICIES}, not {self.nan_policy!r}")

    def set_params(self, **params):
        super().set_params(**params)
        self._validate()
        return self

    # -- online --------------------------------------------------------------------------------------
    def reset(self) -> VelocityPlanner:
        """Forget the previous recommendation: the next step starts at the limit."""
        self.v_prev_ = math.inf
        self.steps_ = 0
        return self

    def step(self, shock: float, speed: float, dt: float, limit: float | None = None) -> float:
        """Take one reading (shock m/s^2, speed m/s, dt s since the last one) and return the
        recommended speed (m/s)."""
        lim = self.speed_limit if limit is None else float(limit)
        if not lim > 0:
            raise ParameterError(f"speed limit must be positive, not {lim} (step {self.steps_})")
        if not (math.isfinite(dt) and dt >= 0):
            raise ParameterError(f"dt must be finite and >= 0, not {dt} (step {self.steps_})")
        if math.isinf(shock) or math.isinf(speed):
            raise DataFormatError("planner input", f"infinite {'shock' if math.isinf(shock) else 'speed'}",
                                  where=f"step {self.steps_}")
        if self.nan_policy == "raise" and (math.isnan(shock) or math.isnan(speed)):
            raise DataFormatError("planner input", f"NaN {'shock' if math.isnan(shock) else 'speed'}",
                                  where=f"step {self.steps_}")
        self.v_prev_ = float(planner_step(self.v_prev_, float(shock), float(speed), lim, float(dt), self.alpha,
                                          self.beta, self.floor, self.min_speed, self.nan_policy == "hold"))
        self.steps_ += 1
        return self.v_prev_

    # -- offline -------------------------------------------------------------------------------------
    def plan(self, shock, speed, *, dt=None, t=None, limit=None, source: str = "planner input") -> np.ndarray:
        """The velocity plan (m/s) over a whole drive: ``shock`` and ``speed`` per sample, with either a
        step ``dt`` (s, scalar or per sample: the time since the previous sample) or the sample times
        ``t``; ``limit`` (m/s) scalar or per sample, default :attr:`speed_limit`. Starts fresh (at the
        limit), as a :meth:`reset` followed by one :meth:`step` per sample would."""
        shock = _as_1d("shock", shock)
        n = len(shock)
        speed = _as_1d("speed", speed, n)
        if len(speed) != n:
            raise ParameterError(f"speed has {len(speed)} values for {n} samples")
        if (dt is None) == (t is None):
            raise ParameterError("give exactly one of dt (step) and t (sample times)")
        if t is not None:
            t = _as_1d("t", t, n)
            steps = np.diff(t)
            if len(t) != n or not (steps > 0).all():
                raise DataFormatError(source, "sample times must strictly increase, one per sample")
            dt = np.r_[0.0, steps]
        dt = _as_1d("dt", dt, n)
        if not (np.isfinite(dt).all() and (dt >= 0).all()):
            raise ParameterError("dt must be finite and >= 0")
        limit = _as_1d("limit", self.speed_limit if limit is None else limit, n)
        if not (limit > 0).all():
            i = int(np.flatnonzero(~(limit > 0))[0])
            raise DataFormatError(source, f"speed limit {limit[i]} is not positive", where=f"sample {i}")
        for name, arr in (("shock", shock), ("speed", speed)):
            if np.isinf(arr).any():
                i = int(np.flatnonzero(np.isinf(arr))[0])
                raise DataFormatError(source, f"infinite {name} {arr[i]}", where=f"sample {i}")
        hold = self.nan_policy == "hold"
        if not hold:
            bad = np.isnan(shock) | np.isnan(speed)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise DataFormatError(source, f"{int(bad.sum())} NaN shock/speed value(s) "
                                              "(nan_policy='hold' plans through them)", where=f"sample {i}")
        out = np.empty(n)
        return _plan(shock, speed, limit, dt, self.alpha, self.beta, self.floor, self.min_speed, hold,
                     math.inf, out)
