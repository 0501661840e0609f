"""Learning alpha and beta from a human driver (thesis 2.4.3).

:meth:`VelocityPlanner.fit` does the learning; this module holds the human's drive
(:class:`HumanTrace`, its rows as the planner's ``X`` and ``y``) and the experiment of fig. 2.3
(:func:`fit_to_human`). The planner runs over the human's own recording (shock and speed as the
human felt them, all data up
to and including each position) and its plan is scored against the human's speed along the route::

    loss = mean_p( psi * |v_h - v_r| ) + alpha / beta           (eq. 2.4)

with psi = 3 where the planner is faster than the human and 1 otherwise, speeds in mph, alpha in G,
beta in mph/s. The mean is the integral over position divided by the route length, so that halves of
different lengths compare. Coordinate descent (on log alpha, log beta) starts from the best point of
a coarse grid, tries one step up and down along each coordinate in turn, keeps improvements and
halves the step when a sweep finds none. Train and test are split by route position, as in fig. 2.3:
the loss is learned on the first part of the route and reported on the rest, where the planner runs
on from the training part (it uses only shock and speed, never the human's labels, to get there).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.io import MPH
from learn2drive.shock import ShockSeries
from learn2drive.shock.extract import check_finite
from learn2drive.speed import model
from learn2drive.speed.model import VelocityPlanner


@dataclasses.dataclass
class HumanTrace:
    """A human's drive, sample by sample: times (s), position along the route (m), the human's speed
    (m/s), shock felt (m/s^2, NaN where unknown) and the speed limit (m/s)."""

    t: np.ndarray
    position: np.ndarray
    speed: np.ndarray
    shock: np.ndarray
    limit: np.ndarray
    source: str = ""

    def __post_init__(self):
        n = len(self.t)
        for name in ("position", "speed", "shock", "limit"):
            if len(getattr(self, name)) != n:
                raise DataFormatError(
                    self.source or "human trace",
                    f"{name} has {len(getattr(self, name))} values for {n} samples",
                )
        if n < 2:
            raise DataFormatError(self.source or "human trace", f"{n} sample(s): a trace needs two")
        if not np.isfinite(self.t).all():
            i = int(np.flatnonzero(~np.isfinite(self.t))[0])
            raise DataFormatError(
                self.source or "human trace", f"non-finite time {self.t[i]}", where=f"sample {i}"
            )
        for name in (
            "position",
            "speed",
            "shock",
            "limit",
        ):  # NaN marks an unknown value; inf is damage
            check_finite(
                self.source or "human trace", name, getattr(self, name), self.t, allow_nan=True
            )

    def __len__(self) -> int:
        return len(self.t)

    @property
    def length(self) -> float:
        return float(np.nanmax(self.position) - np.nanmin(self.position))

    @classmethod
    def from_shock(cls, series: ShockSeries, *, limit=None) -> HumanTrace:
        """The human's trace from extracted shock. ``limit`` (m/s) overrides the drive's limits;
        with neither, the human's own top speed stands in (no limit is known)."""
        if limit is None:
            limit = series.limit
        if limit is None:
            limit = float(np.nanmax(series.speed))
        limit = np.broadcast_to(np.asarray(limit, dtype=np.float64), (len(series),)).copy()
        limit[~np.isfinite(limit)] = (
            np.nanmax(limit) if np.isfinite(limit).any() else np.nanmax(series.speed)
        )
        return cls(series.t, series.distance, series.speed, series.shock, limit, series.source)

    def rows(self, drive: int = 0) -> np.ndarray:
        """The trace as planner input: one row per sample, columns
        :data:`~learn2drive.speed.model.X_COLUMNS` (``drive`` filled with ``drive``)."""
        return np.column_stack(
            [
                np.full(len(self), float(drive)),
                self.t,
                self.position,
                self.speed,
                self.shock,
                self.limit,
            ]
        )

    def take(self, idx) -> HumanTrace:
        return HumanTrace(
            self.t[idx],
            self.position[idx],
            self.speed[idx],
            self.shock[idx],
            self.limit[idx],
            self.source,
        )

    def cut(self, fraction: float) -> int:
        """The first sample of the test part: train is the first ``fraction`` of the route
        length."""
        if not 0 < fraction < 1:
            raise ParameterError(f"train fraction must be in (0, 1), not {fraction}")
        cut = np.nanmin(self.position) + fraction * self.length
        i = int(
            np.searchsorted(np.maximum.accumulate(np.nan_to_num(self.position, nan=-np.inf)), cut)
        )
        if i < 2 or len(self) - i < 2:
            raise DataFormatError(
                self.source or "human trace", "too short to split into train and test"
            )
        return i


def human_Xy(traces: list[HumanTrace]) -> tuple[np.ndarray, np.ndarray]:
    """The planner's ``X`` (drives numbered in order) and ``y`` (the human's speed) of
    ``traces``."""
    X = np.concatenate([tr.rows(i) for i, tr in enumerate(traces)])
    return X, np.concatenate([tr.speed for tr in traces])


def plan_on(trace: HumanTrace, planner: VelocityPlanner) -> np.ndarray:
    """The planner's recommendation at each of the human's samples (holding through unknown
    shock)."""
    return planner.predict(trace.rows(), sources=[trace.source])


def tracking_loss(traces: list[HumanTrace], plans: list[np.ndarray]) -> float:
    """Mean over route length of psi * |v_h - v_r|, in mph."""
    return model.tracking_loss(
        [tr.position for tr in traces],
        [tr.speed for tr in traces],
        plans,
        traces[0].source if traces else "human trace",
    )


def loss(traces: list[HumanTrace], planner: VelocityPlanner) -> tuple[float, float]:
    """(tracking loss in mph, alpha / beta penalty in G per mph/s) of ``planner`` on ``traces``."""
    return tracking_loss(
        traces, [plan_on(tr, planner) for tr in traces]
    ), planner.alpha_g / planner.beta_mph_s


def best_constant_speed(traces: list[HumanTrace]) -> float:
    """The constant speed (m/s) minimising the tracking loss: the length-weighted quantile
    1 / (1 + psi) of the human's speed (faster costs psi times more)."""
    vh = np.concatenate([np.nan_to_num(tr.speed) for tr in traces])
    w = np.concatenate([model.route_weights(tr.position, tr.speed) for tr in traces])
    order = np.argsort(vh)
    cum = np.cumsum(w[order])
    return float(vh[order][np.searchsorted(cum, cum[-1] / (1 + model.PSI_FAST))])


@dataclasses.dataclass
class FitResult:
    """The learned pair and its losses on both halves, with the baselines and the descent's path."""

    alpha_g: float
    beta_mph_s: float
    train_loss: float  # tracking + penalty
    test_loss: float
    train_tracking: float  # mph
    test_tracking: float
    penalty: float
    constant_speed_mph: float  # fitted on train
    constant_train: float  # tracking loss of that constant speed
    constant_test: float
    limits_train: float  # tracking loss of driving the limits alone
    limits_test: float
    race_train: float  # loss (tracking + penalty) of the thesis's race pair (0.25 G, 1 mph/s)
    race_test: float
    start: tuple[float, float]
    path: list[tuple[float, float, float]]  # (alpha_g, beta_mph_s, loss) after each accepted step
    evaluations: int
    traces: list[HumanTrace]
    cuts: list[int]  # first test sample of each trace
    learned: list[HumanTrace] = dataclasses.field(default_factory=list)  # trained on whole

    @property
    def planner(self) -> VelocityPlanner:
        return VelocityPlanner.from_thesis_units(self.alpha_g, self.beta_mph_s)

    @property
    def train(self) -> list[HumanTrace]:
        return self.learned + [tr.take(slice(0, c)) for tr, c in zip(self.traces, self.cuts)]

    @property
    def test(self) -> list[HumanTrace]:
        return [tr.take(slice(c, None)) for tr, c in zip(self.traces, self.cuts)]

    def summary(self) -> dict:
        skip = {"traces", "cuts", "path", "learned"}
        out = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in skip
        }
        out["path"] = [list(p) for p in self.path]
        out["train_length_m"] = float(sum(tr.length for tr in self.train))
        out["test_length_m"] = float(sum(tr.length for tr in self.test))
        out["traces"] = len(self.traces) + len(self.learned)
        return out


def _split_losses(traces, cuts, planner, learned=()) -> tuple[float, float]:
    """Tracking loss on the train part (with the ``learned`` traces, whole) and the test part, the
    planner running over each whole trace."""
    plans = [plan_on(tr, planner) for tr in traces]
    train = tracking_loss(
        [*learned, *(tr.take(slice(0, c)) for tr, c in zip(traces, cuts))],
        [*(plan_on(tr, planner) for tr in learned), *(p[:c] for p, c in zip(plans, cuts))],
    )
    test = tracking_loss(
        [tr.take(slice(c, None)) for tr, c in zip(traces, cuts)],
        [p[c:] for p, c in zip(plans, cuts)],
    )
    return train, test


def fit_to_human(
    traces: HumanTrace | list[HumanTrace],
    *,
    train_fraction: float = 0.5,
    grid: int = 9,
    step: float = math.log(2.0),
    tol: float = 1e-3,
    max_sweeps: int = 60,
    floor: float = 5.0 * MPH,
    learned: list[HumanTrace] = (),
) -> FitResult:
    """Fig. 2.3's experiment: :meth:`VelocityPlanner.fit` on the first ``train_fraction`` of each
    trace's route, the loss reported on the rest, with the baselines (best constant speed, the
    limits alone, the race pair). ``grid`` x ``grid`` log-spaced pairs pick the descent's start
    (``grid=1``: start at the race pair 0.25 G, 1 mph/s). ``learned``: traces learned from before
    (``learn --update``'s earlier logs), trained on whole and not scored."""
    traces = [traces] if isinstance(traces, HumanTrace) else list(traces)
    learned = list(learned)
    if not traces:
        raise ParameterError("no human trace to learn from")
    cuts = [tr.cut(train_fraction) for tr in traces]
    train = learned + [tr.take(slice(0, c)) for tr, c in zip(traces, cuts)]
    test = [tr.take(slice(c, None)) for tr, c in zip(traces, cuts)]
    X, y = human_Xy(train)
    descent = VelocityPlanner(
        floor=floor, grid=grid, descent_step=step, tol=tol, max_sweeps=max_sweeps
    )
    descent.fit(X, y, sources=[tr.source for tr in train])
    a, b = descent.path_[-1][:2]  # the pair in thesis units, as the descent left it
    planner = VelocityPlanner.from_thesis_units(a, b, floor=floor)
    pen = planner.alpha_g / planner.beta_mph_s
    tr_track, te_track = _split_losses(traces, cuts, planner, learned)
    race = VelocityPlanner.preset("race", floor=floor)
    race_tr, race_te = _split_losses(traces, cuts, race, learned)
    race_pen = race.alpha_g / race.beta_mph_s
    const = best_constant_speed(train)
    return FitResult(
        alpha_g=a,
        beta_mph_s=b,
        train_loss=tr_track + pen,
        test_loss=te_track + pen,
        train_tracking=tr_track,
        test_tracking=te_track,
        penalty=pen,
        constant_speed_mph=const / MPH,
        constant_train=tracking_loss(train, [np.full(len(t), const) for t in train]),
        constant_test=tracking_loss(test, [np.full(len(t), const) for t in test]),
        limits_train=tracking_loss(train, [t.limit for t in train]),
        limits_test=tracking_loss(test, [t.limit for t in test]),
        race_train=race_tr + race_pen,
        race_test=race_te + race_pen,
        start=descent.start_,
        path=descent.path_,
        evaluations=descent.n_evaluations_,
        traces=traces,
        cuts=cuts,
        learned=learned,
    )
