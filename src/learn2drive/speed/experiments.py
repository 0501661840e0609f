"""The experiments of thesis ch. 2 as functions from data to plain result objects (no printing, no
plots).

* :func:`filter_response` -- the true response of the shock filters (the thesis's 40 taps and
  better).
* :func:`fit_experiment` -- learn (alpha, beta) from a human's drive, train / test by position (fig.
  2.3).
* :func:`events` -- per-event shock with the planner vs speed limits alone on one stretch (figs.
  2.4, 2.5).
* :func:`where_slowed` -- where the planner set the speed and by how much, per 1/10 mile (fig. 2.6).
* :func:`tradeoff` -- completion time vs L4 shock, alpha fixed and beta swept, per route (fig. 2.7).
* :func:`route_table` -- L4, VDV and time against limits alone, per route and planner.
* :func:`real_data` -- filter and planner on the comma2k19 segment and on every KITTI oxts drive.
* :func:`closed_loop` -- the planner driving the simulator itself, against the map-based replay.

Simulated drives come from :func:`load_drive` with ``"sim:<route>"``; the evaluation maps a road
from the human's drive (filtered shock / speed per position) and replays any plan over it (thesis
2.5.2).
"""

from __future__ import annotations

import dataclasses
import glob
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from learn2drive.errors import DataFormatError, Learn2DriveError, ParameterError
from learn2drive.io import MILE, MPH, Drive, G, open_drive
from learn2drive.progress import Progress, silent
from learn2drive.shock import (
    BandClippedWarning,
    FilterResponse,
    FilterSpec,
    RoughnessMap,
    ShockSeries,
    extract_shock,
    frequency_response,
)
from learn2drive.speed.learn import FitResult, HumanTrace, fit_to_human, loss, plan_on
from learn2drive.speed.model import VelocityPlanner
from learn2drive.speed.replay import Replay, replay


# -- data ------------------------------------------------------------------------------------------
def load_drive(
    spec: str | Path, *, miles: float = 10.0, seed: int = 1, human: str | None = None
) -> Drive:
    """``"sim:<route>"`` simulates ``miles`` of that route with the human driver (no laser;
    ``human`` names its model, :data:`learn2drive.sim.driver.HUMANS`, default the route's); anything
    else is a log path for :func:`learn2drive.io.open_drive`."""
    spec = str(spec)
    if spec.startswith("sim:"):
        from learn2drive.sim import simulate

        return simulate(spec[4:], miles, seed, driver="human", lasers=0, human=human)
    return open_drive(spec)


@dataclasses.dataclass
class Road:
    """A drive reduced to what ch. 2 needs: its shock series, the roughness map and the human's
    trace."""

    name: str
    shock: ShockSeries
    map: RoughnessMap | None  # None when too little of the drive is fast enough to map
    trace: HumanTrace
    notes: list[str] = dataclasses.field(default_factory=list)


def road_from_drive(
    drive: Drive, *, preset: str | FilterSpec = "thesis", cruise: bool = False
) -> Road:
    """Shock, roughness map and human trace of ``drive``. ``cruise`` scales the limits the planner
    gets while learning by the human's median fraction of them (see :func:`fit_experiment`)."""
    series = extract_shock(drive, preset=preset)
    notes = list(series.notes)
    try:
        road = RoughnessMap.from_shock(series)
    except DataFormatError as exc:
        road = None
        notes.append(f"no roughness map: {exc}")
    limit = None
    if cruise and series.limit is not None:
        ok = np.isfinite(series.speed) & np.isfinite(series.limit) & (series.speed > 0)
        limit = series.limit * float(np.median(series.speed[ok] / series.limit[ok]))
    return Road(drive.name, series, road, HumanTrace.from_shock(series, limit=limit), notes)


# -- filter response
# -----------------------------------------------------------------------------------
@dataclasses.dataclass
class FilterResponseResult:
    responses: list[FilterResponse]

    def rows(self) -> list[dict]:
        return [r.summary() for r in self.responses]


def filter_response(
    presets: Sequence[str] = ("thesis-literal", "thesis", "fir-long", "iir"),
    rates: Sequence[float] = (100.0, 10.0),
) -> FilterResponseResult:
    """Measured responses of each preset at each rate (10 Hz: KITTI oxts, band clipped)."""
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BandClippedWarning)  # the summary shows the clipped band
        for fs in rates:
            out += [frequency_response(p, fs, name=p) for p in presets]
    return FilterResponseResult(out)


# -- fig. 2.3
# ------------------------------------------------------------------------------------------
@dataclasses.dataclass
class FitExperiment:
    """A fit to one or more human drives, with the curves of fig. 2.3 (train and test)."""

    fit: FitResult
    names: list[str]
    curves: list[dict[str, np.ndarray]]  # per trace: position, human, plan, limit (SI), cut index

    def rows(self) -> list[dict]:
        f = self.fit
        pair = f"({f.alpha_g:.3f} G, {f.beta_mph_s:.3f} mph/s)"
        race = VelocityPlanner.preset("race")
        race_pen = race.alpha_g / race.beta_mph_s
        return [
            {
                "planner": f"learned {pair}",
                "train_loss": f.train_loss,
                "test_loss": f.test_loss,
                "train_tracking_mph": f.train_tracking,
                "test_tracking_mph": f.test_tracking,
            },
            {
                "planner": "race (0.25 G, 1 mph/s)",
                "train_loss": f.race_train,
                "test_loss": f.race_test,
                "train_tracking_mph": f.race_train - race_pen,
                "test_tracking_mph": f.race_test - race_pen,
            },
            {
                "planner": f"constant {f.constant_speed_mph:.1f} mph",
                "train_loss": f.constant_train,
                "test_loss": f.constant_test,
                "train_tracking_mph": f.constant_train,
                "test_tracking_mph": f.constant_test,
            },
            {
                "planner": "speed limits alone",
                "train_loss": f.limits_train,
                "test_loss": f.limits_test,
                "train_tracking_mph": f.limits_train,
                "test_tracking_mph": f.limits_test,
            },
        ]


def fit_experiment(
    roads: Road | Sequence[Road], *, train_fraction: float = 0.5, grid: int = 9
) -> FitExperiment:
    """Learn (alpha, beta) from the human traces of ``roads`` (thesis 2.4.3, fig. 2.3)."""
    roads = [roads] if isinstance(roads, Road) else list(roads)
    fit = fit_to_human([r.trace for r in roads], train_fraction=train_fraction, grid=grid)
    curves = []
    for tr, cut in zip(fit.traces, fit.cuts):
        curves.append(
            {
                "position": tr.position,
                "human": tr.speed,
                "plan": plan_on(tr, fit.planner),
                "limit": tr.limit,
                "cut": cut,
            }
        )
    return FitExperiment(fit, [r.name for r in roads], curves)


# -- figs. 2.4 / 2.5
# -----------------------------------------------------------------------------------
@dataclasses.dataclass
class EventResult:
    """Peak |shock| per event (one per ``event_m`` of road) with the planner and with limits
    alone."""

    name: str
    miles: tuple[float, float]
    alpha_g: float
    beta_mph_s: float
    limits_g: np.ndarray
    planner_g: np.ndarray

    def row(self) -> dict:
        above = self.limits_g > self.alpha_g
        return {
            "stretch": self.name,
            "miles": f"{self.miles[0]:g}-{self.miles[1]:g}",
            "events": len(self.limits_g),
            "above_alpha_limits": int(above.sum()),
            "above_alpha_planner": int((self.planner_g > self.alpha_g).sum()),
            "max_g_limits": float(self.limits_g.max()),
            "max_g_planner": float(self.planner_g.max()),
            "mean_ratio": float(
                np.mean(self.planner_g[self.limits_g > 0] / self.limits_g[self.limits_g > 0])
            ),
        }


def _peaks(position: np.ndarray, value: np.ndarray, bin_m: float) -> np.ndarray:
    which = ((position - position[0]) // bin_m).astype(np.int64)
    out = np.zeros(which[-1] + 1)
    np.maximum.at(out, which, np.abs(value))
    return out


def events(
    road: RoughnessMap,
    planner: VelocityPlanner,
    *,
    miles: tuple[float, float] = (0.0, 7.0),
    event_m: float = 5.0,
    name: str = "",
) -> EventResult:
    """Replay the stretch ``miles`` with ``planner`` and with limits alone; peak shock per event."""
    if not (0 <= miles[0] < miles[1]) or not event_m > 0:
        raise ParameterError(f"need 0 <= start < end miles and event_m > 0, got {miles}, {event_m}")
    p0 = road.position[0]
    stretch = road.between(p0 + miles[0] * MILE, p0 + miles[1] * MILE)
    if len(stretch) < 2:
        raise DataFormatError(
            road.source or name, f"no mapped road between miles {miles[0]} and {miles[1]}"
        )
    base, plan = replay(stretch, None), replay(stretch, planner)
    return EventResult(
        name or road.source,
        miles,
        planner.alpha_g,
        planner.beta_mph_s,
        _peaks(stretch.position, base.shock, event_m) / G,
        _peaks(stretch.position, plan.shock, event_m) / G,
    )


# -- fig. 2.6
# ------------------------------------------------------------------------------------------
@dataclasses.dataclass
class SlowdownResult:
    name: str
    bin_start_miles: np.ndarray
    max_cut_mph: np.ndarray
    roughness_peak_g_per_mph: np.ndarray
    planner_fraction: float

    def row(self) -> dict:
        return {
            "route": self.name,
            "planner_set_fraction": self.planner_fraction,
            "bins_slowed": int((self.max_cut_mph > 0.05).sum()),
            "bins": len(self.max_cut_mph),
            "largest_cut_mph": float(self.max_cut_mph.max()),
            "largest_cut_at_mile": float(self.bin_start_miles[np.argmax(self.max_cut_mph)]),
        }


def where_slowed(
    road: RoughnessMap, planner: VelocityPlanner, *, bin_miles: float = 0.1, name: str = ""
) -> SlowdownResult:
    """Where the planner set the speed and its largest cut below the limit per ``bin_miles`` (fig.
    2.6)."""
    r = replay(road, planner)
    starts, cut = r.slowdown(bin_miles * MILE)
    _, peak = road.profile(bin_miles * MILE)
    n = min(len(starts), len(peak))
    return SlowdownResult(
        name or road.source,
        (starts[:n] - road.position[0]) / MILE,
        cut[:n] / MPH,
        peak[:n] * MPH / G,
        r.planner_fraction,
    )


# -- fig. 2.7 and the route table
# ----------------------------------------------------------------------
@dataclasses.dataclass
class Score:
    """One plan on one route, normalised to speed limits alone on the same route."""

    route: str
    planner: str
    alpha_g: float
    beta_mph_s: float
    time_ratio: float
    l4_ratio: float
    vdv_ratio: float
    planner_fraction: float
    time_s: float
    l4: float

    @classmethod
    def of(cls, route: str, label: str, run: Replay, base: Replay, vdv_base: float) -> Score:
        p = run.planner
        return cls(
            route,
            label,
            p.alpha_g if p else float("nan"),
            p.beta_mph_s if p else float("nan"),
            run.completion_time / base.completion_time,
            run.l4 / base.l4 if base.l4 > 0 else float("nan"),
            run.vdv() / vdv_base if vdv_base > 0 else float("nan"),
            run.planner_fraction if p else 0.0,
            run.completion_time,
            run.l4,
        )


@dataclasses.dataclass
class TradeoffResult:
    """Per route: (time ratio, L4 ratio) for each beta at fixed alpha, and the learned pair's
    point."""

    alpha_g: float
    betas_mph_s: np.ndarray
    curves: dict[str, tuple[np.ndarray, np.ndarray]]
    learned: dict[str, Score]

    def least_l4_within(self, route: str, time_increase: float = 0.05) -> float:
        """The least L4 ratio on ``route``'s curve among the betas that cost at most
        ``time_increase`` (0.05: +5 %) completion time; NaN when none does."""
        times, shocks = self.curves[route]
        ok = times <= 1.0 + time_increase
        return float(shocks[ok].min()) if ok.any() else float("nan")


def tradeoff(
    roads: dict[str, RoughnessMap],
    *,
    alpha_g: float = 0.25,
    betas_mph_s: Sequence[float] = tuple(np.geomspace(0.1, 10.0, 20)),
    learned: VelocityPlanner | None = None,
) -> TradeoffResult:
    """Fig. 2.7: alpha fixed, beta swept, completion time and L4 normalised to limits alone."""
    betas = np.asarray(betas_mph_s, dtype=np.float64)
    if not (betas > 0).all() or not alpha_g > 0:
        raise ParameterError("alpha and every beta must be positive")
    curves, marks = {}, {}
    for name, road in roads.items():
        base = replay(road, None)
        times, shocks = np.empty(len(betas)), np.empty(len(betas))
        for i, b in enumerate(betas):
            r = replay(road, VelocityPlanner.from_thesis_units(alpha_g, b))
            times[i], shocks[i] = r.completion_time / base.completion_time, r.l4 / base.l4
        curves[name] = (times, shocks)
        if learned is not None:
            marks[name] = Score.of(name, "learned", replay(road, learned), base, base.vdv())
    return TradeoffResult(alpha_g, betas, curves, marks)


def route_table(
    roads: dict[str, RoughnessMap], planners: dict[str, VelocityPlanner]
) -> list[Score]:
    """Every planner on every route against speed limits alone (L4, VDV, time, planner fraction)."""
    rows = []
    for name, road in roads.items():
        base = replay(road, None)
        vb = base.vdv()
        rows.append(Score.of(name, "limits alone", base, base, vb))
        for label, planner in planners.items():
            rows.append(Score.of(name, label, replay(road, planner), base, vb))
    return rows


def frontier(
    road: RoughnessMap,
    *,
    l4_target: float = 0.5,
    alphas_g: Sequence[float] = tuple(np.geomspace(0.1, 2.0, 14)),
    betas_mph_s: Sequence[float] = (0.5, 1.0, 2.0, 4.0),
) -> VelocityPlanner | None:
    """The (alpha, beta) of a small grid that reaches ``l4_target`` x the L4 of limits alone in the
    least time; ``None`` when none does. Says what the road allows, whatever a human teaches."""
    base = replay(road, None)
    best, best_time = None, np.inf
    for a in alphas_g:
        for b in betas_mph_s:
            p = VelocityPlanner.from_thesis_units(a, b)
            r = replay(road, p)
            if r.l4 <= l4_target * base.l4 and r.completion_time < best_time:
                best, best_time = p, r.completion_time
    return best


# -- closed loop
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass
class ClosedLoopScore:
    """One planner driving the simulator live (causal filter), and the map replay of the same
    planner, both against speed limits alone. L4 here is per metre (sum of shock^4 x distance), so
    that runs at different speeds compare."""

    route: str
    planner: str
    loop_time_ratio: float
    loop_l4_ratio: float
    loop_vdv_ratio: float
    replay_time_ratio: float
    replay_l4_ratio: float
    replay_vdv_ratio: float


def _l4_per_m(shock: np.ndarray, distance: np.ndarray) -> float:
    return float(np.sum((np.nan_to_num(shock[:-1]) / G) ** 4 * np.diff(distance)))


def closed_loop(
    routes: Sequence[str],
    planners: dict[str, VelocityPlanner],
    *,
    miles: float = 2.0,
    seed: int = 3,
    preset: str = "thesis",
    progress: Progress = silent,
) -> list[ClosedLoopScore]:
    """Drive each route with speed limits alone and with each planner in the loop (a
    :class:`~learn2drive.speed.online.LivePlanner` fed the raw IMU every 10 ms), and replay the same
    planners over the map of the human's drive: does the map-based evaluation predict the loop?"""
    from learn2drive.shock import vdv
    from learn2drive.sim import simulate
    from learn2drive.speed.online import LivePlanner

    rows = []
    steps = len(routes) * (1 + len(planners))
    for r, route in enumerate(routes):
        progress(r * (1 + len(planners)), steps, f"{route}: human map, limits alone")
        road = RoughnessMap.from_shock(
            extract_shock(simulate(route, miles, seed, lasers=0), preset=preset)
        )
        base_replay = replay(road, None)
        base_run = extract_shock(
            simulate(route, miles, seed, lasers=0, driver="limit"), preset=preset
        )
        base_l4, base_vdv = (
            _l4_per_m(base_run.shock, base_run.distance),
            vdv(base_run.shock, base_run.fs),
        )
        for j, (label, planner) in enumerate(planners.items(), 1):
            progress(r * (1 + len(planners)) + j, steps, f"{route}: {label}")
            run = extract_shock(
                simulate(route, miles, seed, lasers=0, driver=LivePlanner(planner, preset=preset)),
                preset=preset,
            )
            rep = replay(road, planner)
            rows.append(
                ClosedLoopScore(
                    route,
                    label,
                    run.t[-1] / base_run.t[-1],
                    _l4_per_m(run.shock, run.distance) / base_l4,
                    vdv(run.shock, run.fs) / base_vdv,
                    rep.completion_time / base_replay.completion_time,
                    _l4_per_m(rep.shock, road.position)
                    / _l4_per_m(base_replay.shock, road.position),
                    rep.vdv() / base_replay.vdv(),
                )
            )
    progress(steps, steps)
    return rows


# -- real data
# -----------------------------------------------------------------------------------------
@dataclasses.dataclass
class RealResult:
    """Filter and planner on real logs, and a fit to the KITTI human driver."""

    comma: dict | None
    kitti: list[dict]
    fit: FitExperiment | None
    skipped: list[str]


def _drive_row(road: Road, planner: VelocityPlanner) -> dict:
    tr = road.trace
    plan = plan_on(tr, planner)
    track, pen = loss([tr], planner)
    s = road.shock.summary()
    return {
        "drive": road.name,
        "fs_hz": s["fs_hz"],
        "band_hz": s["band_hz"],
        "band_clipped": s["band_clipped"],
        "seconds": float(tr.t[-1] - tr.t[0]),
        "distance_m": s["distance_m"],
        "gaps": len(road.shock.gaps),
        "shock_rms_g": s["shock_rms_g"],
        "shock_max_g": s["shock_max_g"],
        "ruggedness_p99_g_per_mph": s["ruggedness_p99_g_per_mph"],
        "mapped_readings": len(road.map) if road.map is not None else 0,
        "planner_set_fraction": float(np.mean(plan < tr.limit * (1 - 1e-9))),
        "race_tracking_mph": track,
        "human_mean_mph": float(np.nanmean(tr.speed) / MPH),
    }


def _usable_row(road: Road, planner: VelocityPlanner) -> dict:
    """:func:`_drive_row`, refused when a number in it is not finite (a drive with no computable
    shock)."""
    row = _drive_row(road, planner)
    bad = [k for k, v in row.items() if isinstance(v, float) and not np.isfinite(v)]
    if bad:
        raise DataFormatError(
            road.shock.source or road.name,
            f"no finite {', '.join(bad)} (too little filtered shock or known speed)",
        )
    return row


def real_data(
    data: str | Path,
    *,
    preset: str | FilterSpec = "thesis",
    train_fraction: float = 0.5,
    progress: Progress = silent,
) -> RealResult:
    """Run filter and planner on ``data``/imu/comma2k19 (100 Hz) and every ``data``/imu/kitti_oxts
    drive (10 Hz, band clipped), then fit (alpha, beta) to the KITTI human over all drives (first
    part of each drive's route to train, the rest to test) and compare with the best constant speed.

    A damaged drive is skipped and listed, by name, with what is wrong; a folder holding neither
    kind of drive, or only damaged ones, is refused."""
    data = Path(data)
    if not data.is_dir():
        raise DataFormatError(data, "no such data folder")
    comma_glob, kitti_glob = ("imu", "comma2k19", "*", "*", "*"), ("imu", "kitti_oxts", "*_oxts")
    segs = sorted(glob.glob(str(data.joinpath(*comma_glob))))
    segs = [s for s in segs if Path(s, "processed_log").is_dir()]
    folders = sorted(glob.glob(str(data.joinpath(*kitti_glob))))
    if not segs and not folders:
        raise DataFormatError(
            data,
            f"no drive found: looked for comma2k19 segments "
            f"({'/'.join(comma_glob)}/processed_log) and KITTI oxts drives "
            f"({'/'.join(kitti_glob)})",
        )
    steps = bool(segs) + len(folders) + 1  # the comma2k19 segment, the KITTI drives, the fit
    race = VelocityPlanner.preset("race")
    skipped: list[str] = []
    comma = None
    if segs:
        progress(0, steps, f"comma2k19 {Path(segs[0]).parent.name}")
        try:
            comma = _usable_row(road_from_drive(open_drive(segs[0]), preset=preset), race)
        except (Learn2DriveError, OSError) as exc:
            skipped.append(f"{segs[0]}: {_reason(exc)}")
    kitti_rows, roads = [], []
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore", BandClippedWarning
        )  # every oxts drive is 10 Hz: noted per row
        for i, folder in enumerate(folders):
            progress(bool(segs) + i, steps, f"kitti {Path(folder).name}")
            try:
                road = road_from_drive(open_drive(folder), preset=preset)
                road.trace.cut(train_fraction)
                row = _usable_row(road, race)
            except (Learn2DriveError, OSError) as exc:
                skipped.append(f"{Path(folder).name}: {_reason(exc)}")
                continue
            roads.append(road)
            kitti_rows.append(row)
    if comma is None and not roads:
        raise DataFormatError(
            data, f"none of its {len(segs) + len(folders)} drive(s) is usable; first: {skipped[0]}"
        )
    fit = None
    if roads:
        progress(steps - 1, steps, f"fitting to the KITTI human over {len(roads)} drives")
        fit = fit_experiment(roads, train_fraction=train_fraction)
    progress(steps, steps)
    return RealResult(comma, kitti_rows, fit, skipped)


def _reason(exc: BaseException) -> str:
    if isinstance(exc, OSError):
        return f"{exc.filename or ''}: {exc.strerror or exc}"
    return str(exc)


# -- how real drivers slow for rough road (issue 24: calibrating the simulated human) -------------
@dataclasses.dataclass
class HumanDrivingResult:
    """How the real drivers in the shared data slow for rough road (docs/human_driver.md).

    Pothole trips (phone, 5 Hz GPS speed, marked pothole hits): ``hits`` pothole hits, of which
    ``clusters`` first hits (no hit in the ``cluster_s`` before); ``hit_speed_ratio`` the median
    speed at a hit over the trip's median moving speed; ``lags_s`` and, per lag, the mean speed
    ratio v(hit + lag) / v(hit) after first hits (``after_hit``) and after speed-matched control
    instants of the same trips (``after_control``); ``approach`` / ``approach_control`` the same
    for v(hit) / v(hit - lag) (anticipation shows as a lower approach ratio); ``later_hit_ratio``
    the median speed of a cluster's later hits over its first; ``accel_p50_mph_s`` /
    ``accel_p90_mph_s`` how fast these drivers speed up (positive dv/dt over 1 s, above 2 m/s).

    Shock logs (KITTI oxts 10 Hz, band clipped; the comma2k19 segment 100 Hz): ``speed_bins_mph``
    and per bin the mean 1 s band-passed shock RMS (``shock_rms_g``) and window count
    (``windows``); ``rough_dv_mph`` / ``smooth_dv_mph`` the mean speed change over the next
    ``ahead_s`` after the roughest 10 % of windows (shock / speed) and after the smoothest half,
    speed-matched per bin; ``comma`` the segment's mean speed, shock RMS and shock-speed
    correlation.
    """

    hits: int
    clusters: int
    hit_speed_ratio: float
    lags_s: np.ndarray
    after_hit: np.ndarray
    after_control: np.ndarray
    approach: np.ndarray
    approach_control: np.ndarray
    later_hit_ratio: float
    accel_p50_mph_s: float
    accel_p90_mph_s: float
    speed_bins_mph: np.ndarray
    shock_rms_g: np.ndarray
    windows: np.ndarray
    rough_dv_mph: float
    smooth_dv_mph: float
    ahead_s: float
    comma: dict | None
    kitti_drives: int
    skipped: list[str]

    def shock_speed_exponent(self, lo_mph: float = 10.0, hi_mph: float = 30.0) -> float:
        """p of shock RMS ~ speed^p, fitted (log-log) over the speed bins within lo..hi mph: 1 is
        the thesis's eq. 2.1; an ISO 8608 road of waviness w gives (w - 1) / 2
        (docs/human_driver.md)."""
        mid = 0.5 * (self.speed_bins_mph[1:] + self.speed_bins_mph[:-1])
        use = (mid >= lo_mph) & (mid <= hi_mph) & (self.windows >= 20) & (self.shock_rms_g > 0)
        if use.sum() < 2:
            return float("nan")
        return float(np.polyfit(np.log(mid[use]), np.log(self.shock_rms_g[use]), 1)[0])

    def summary(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        out["shock_speed_exponent_10_30_mph"] = self.shock_speed_exponent()
        return out


def _pothole_trip(path: str, lags: np.ndarray, cluster_s: float, rng):
    """Speed ratios after / before first hits and speed-matched controls of one phone trip."""
    drive = open_drive(path, time_policy="spread")  # trip 1 has whole-second stamps only
    t, v = drive["speed"].t, drive["speed"]["speed"]
    hits = drive["potholes"].t if "potholes" in drive.streams else np.zeros(0)
    hits = hits[(hits > t[0] + lags[-1]) & (hits < t[-1] - lags[-1])]
    first = hits[np.r_[True, np.diff(hits) > cluster_s]] if len(hits) else hits
    later = []
    for a in first:
        group = hits[(hits > a) & (hits < a + cluster_s)]
        later += list(np.interp(group, t, v) / max(np.interp(a, t, v), 0.5))
    moving = v > 2.0
    quiet = np.ones(len(t), bool)
    for h in hits:
        quiet &= np.abs(t - h) > lags[-1]
    quiet &= (t > t[0] + lags[-1]) & (t < t[-1] - lags[-1]) & moving
    ev, ctl = [], []
    for a in first:
        va = np.interp(a, t, v)
        pool = t[quiet & (np.abs(v - va) < max(0.1 * va, 0.5))]
        for c in rng.choice(pool, min(len(pool), 50), replace=False) if len(pool) else []:
            ctl.append([np.interp(c + lags, t, v), np.interp(c - lags, t, v), np.interp(c, t, v)])
        ev.append([np.interp(a + lags, t, v), np.interp(a - lags, t, v), va])
    dv = np.diff(np.interp(np.arange(t[0], t[-1], 1.0), t, v))
    fast = np.interp(np.arange(t[0], t[-1] - 1.0, 1.0), t, v) > 2.0
    return (
        len(hits),
        np.interp(hits, t, v) / np.median(v[moving]),
        ev,
        ctl,
        later,
        dv[(dv > 0) & fast[: len(dv)]],
    )


def _ratios(rows, k: int) -> np.ndarray:
    """Mean over rows of (v(+lag) / v(0)) for k=0, (v(0) / v(-lag)) for k=1."""
    if not rows:
        return np.zeros(0)
    num = np.array([r[0] / max(r[2], 0.5) for r in rows]) if k == 0 else None
    if k == 1:
        num = np.array([r[2] / np.maximum(r[1], 0.5) for r in rows])
    return num.mean(axis=0)


def _shock_windows(series: ShockSeries, window_s: float, ahead: int):
    """Per ``window_s`` window of a shock log: mean speed, shock RMS and the speed change ``ahead``
    windows later (NaN at the end); windows with less than 80 % of their samples are left out."""
    ok = np.isfinite(series.shock) & np.isfinite(series.speed)
    t, sh, v = series.t[ok], series.shock[ok], series.speed[ok]
    b = ((t - t[0]) // window_s).astype(np.int64)
    n = int(b[-1]) + 1
    cnt = np.bincount(b, minlength=n)
    rms = np.sqrt(np.bincount(b, sh * sh, n) / np.maximum(cnt, 1))
    vm = np.bincount(b, v, n) / np.maximum(cnt, 1)
    dv = np.full(n, np.nan)
    dv[:-ahead] = vm[ahead:] - vm[:-ahead]
    good = cnt >= 0.8 * np.median(cnt)
    return vm[good], rms[good], dv[good]


def human_driving(
    data: str | Path,
    *,
    lags_s: Sequence[float] = (1.0, 2.0, 3.0, 5.0, 8.0, 10.0),
    cluster_s: float = 10.0,
    window_s: float = 1.0,
    ahead_s: float = 3.0,
    speed_bins_mph: Sequence[float] = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0),
    seed: int = 0,
) -> HumanDrivingResult:
    """Measure how the human drivers of ``data`` (the shared data folder) slow for rough road: speed
    around marked pothole hits in the phone trips (against speed-matched instants of the same
    trips),
    and speed against band-passed shock in the KITTI oxts drives and the comma2k19 segment."""
    data = Path(data)
    lags = np.asarray(lags_s, dtype=np.float64)
    if not (lags > 0).all() or not cluster_s > 0 or not window_s > 0 or not ahead_s >= window_s:
        raise ParameterError("lags, cluster_s and window_s must be positive, ahead_s >= window_s")
    rng = np.random.default_rng(seed)
    trips = sorted(glob.glob(str(data / "imu" / "potholes_pittsburgh" / "trip*_sensors.csv")))
    segs = [
        s
        for s in sorted(glob.glob(str(data / "imu" / "comma2k19" / "*" / "*" / "*")))
        if Path(s, "processed_log").is_dir()
    ]
    folders = sorted(glob.glob(str(data / "imu" / "kitti_oxts" / "*_oxts")))
    if not trips and not folders:
        raise DataFormatError(data, "no pothole trip and no KITTI oxts drive in this data folder")
    n_hits, hit_ratio, ev, ctl, later, ups = 0, [], [], [], [], []
    for trip in trips:
        n, hr, e, c, lt, up = _pothole_trip(trip, lags, cluster_s, rng)
        n_hits += n
        hit_ratio.append(hr)
        ev += e
        ctl += c
        later += lt
        ups.append(up)
    ups = np.concatenate(ups) / MPH if ups else np.zeros(0)
    skipped: list[str] = []
    vs, rs, dvs = [], [], []
    ahead = max(1, int(round(ahead_s / window_s)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BandClippedWarning)  # oxts is 10 Hz: the band is clipped
        for folder in folders:
            try:
                v, r, dv = _shock_windows(extract_shock(open_drive(folder)), window_s, ahead)
            except (Learn2DriveError, OSError) as exc:
                skipped.append(f"{Path(folder).name}: {_reason(exc)}")
                continue
            vs.append(v)
            rs.append(r)
            dvs.append(dv)
    comma = None
    if segs:
        s = extract_shock(open_drive(segs[0]))
        v, r, _ = _shock_windows(s, window_s, ahead)
        comma = {
            "segment": Path(segs[0]).parent.name,
            "mean_speed_mph": float(v.mean() / MPH),
            "shock_rms_g": float(np.sqrt(np.mean(r**2)) / G),
            "shock_speed_correlation": float(np.corrcoef(v, r)[0, 1]),
        }
    v = np.concatenate(vs) if vs else np.zeros(0)
    r = np.concatenate(rs) if rs else np.zeros(0)
    dv = np.concatenate(dvs) if dvs else np.zeros(0)
    edges = np.asarray(speed_bins_mph, dtype=np.float64)
    which = np.digitize(v / MPH, edges) - 1
    inside = (which >= 0) & (which < len(edges) - 1)
    counts = np.bincount(which[inside], minlength=len(edges) - 1)
    rms = np.bincount(which[inside], r[inside], len(edges) - 1) / np.maximum(counts, 1) / G
    rug = r / np.maximum(v, 1.0)
    use = inside & np.isfinite(dv)
    rough_dv = smooth_dv = float("nan")
    if use.sum() >= 20:
        q50, q90 = np.quantile(rug[use], [0.5, 0.9])
        diffs, weights = [], []
        for k in range(len(edges) - 1):  # speed-matched: rough vs smooth within each speed bin
            hi = use & (which == k) & (rug > q90)
            lo = use & (which == k) & (rug <= q50)
            if hi.sum() >= 5 and lo.sum() >= 5:
                diffs.append((dv[hi].mean(), dv[lo].mean()))
                weights.append(hi.sum())
        if diffs:
            d = np.array(diffs) / MPH
            rough_dv, smooth_dv = (float(x) for x in np.average(d, axis=0, weights=weights))
    return HumanDrivingResult(
        hits=n_hits,
        clusters=len(ev),
        hit_speed_ratio=float(np.median(np.concatenate(hit_ratio))) if hit_ratio else np.nan,
        lags_s=lags,
        after_hit=_ratios(ev, 0),
        after_control=_ratios(ctl, 0),
        approach=_ratios(ev, 1),
        approach_control=_ratios(ctl, 1),
        later_hit_ratio=float(np.median(later)) if later else float("nan"),
        accel_p50_mph_s=float(np.median(ups)) if len(ups) else float("nan"),
        accel_p90_mph_s=float(np.percentile(ups, 90)) if len(ups) else float("nan"),
        speed_bins_mph=edges,
        shock_rms_g=rms,
        windows=counts,
        rough_dv_mph=rough_dv,
        smooth_dv_mph=smooth_dv,
        ahead_s=ahead_s,
        comma=comma,
        kitti_drives=len(vs),
        skipped=skipped,
    )


@dataclasses.dataclass
class RuggedByKindResult:
    """Per roughness kind of a simulated drive: how many stretches, the median over them of the
    peak band-passed shock per mph per unit severity (G/mph, what the calibrated human expects:
    :data:`learn2drive.sim.driver.DriverConfig.rugged_g_per_mph`) and of the crest factor (peak /
    RMS shock on the stretch)."""

    kinds: list[str]
    stretches: list[int]
    peak_g_per_mph: list[float]
    crest: list[float]

    def rows(self) -> list[dict]:
        return [
            {"kind": k, "stretches": n, "peak_g_per_mph_at_severity_1": p, "crest_factor": c}
            for k, n, p, c in zip(self.kinds, self.stretches, self.peak_g_per_mph, self.crest)
        ]


def rugged_by_kind(drive: Drive, *, preset: str | FilterSpec = "thesis") -> RuggedByKindResult:
    """Measure each roughness kind's peak shock per mph on a simulated ``drive`` (its ground truth
    names the stretches); drive it at the limits (``driver="limit"``) to measure the road alone."""
    truth = drive.meta.get("truth")
    if truth is None:
        raise ParameterError(f"drive {drive.name!r} has no simulator ground truth")
    from learn2drive.sim.terrain import KINDS

    series = extract_shock(drive, preset=preset)
    pos, shock = series.distance, np.abs(series.shock)
    with np.errstate(invalid="ignore", divide="ignore"):
        rug = shock / np.maximum(series.speed, 1.0) * MPH / G
    per = {k: ([], []) for k in range(1, len(KINDS))}
    for r in truth.route.stretches:
        inside = (pos >= r[0]) & (pos < r[1]) & np.isfinite(rug)
        if inside.sum() < 10:
            continue
        kind, sev = int(r[2]), float(r[7])
        per[kind][0].append(np.max(rug[inside]) / sev)
        per[kind][1].append(np.max(shock[inside]) / np.sqrt(np.mean(shock[inside] ** 2)))
    nan = float("nan")
    return RuggedByKindResult(
        kinds=list(KINDS[1:]),
        stretches=[len(per[k][0]) for k in per],
        peak_g_per_mph=[float(np.median(per[k][0])) if per[k][0] else nan for k in per],
        crest=[float(np.median(per[k][1])) if per[k][1] else nan for k in per],
    )


__all__ = [
    "ClosedLoopScore",
    "EventResult",
    "FilterResponseResult",
    "FitExperiment",
    "HumanDrivingResult",
    "RealResult",
    "RuggedByKindResult",
    "Road",
    "Score",
    "SlowdownResult",
    "TradeoffResult",
    "closed_loop",
    "events",
    "filter_response",
    "fit_experiment",
    "frontier",
    "human_driving",
    "load_drive",
    "real_data",
    "road_from_drive",
    "route_table",
    "rugged_by_kind",
    "tradeoff",
    "where_slowed",
]
