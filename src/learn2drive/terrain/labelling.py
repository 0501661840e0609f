"""Self-supervised labels (thesis 3.6): IMU shock felt at the rear wheels labels the laser points
seen earlier, from farther away, of the ground those wheels then rolled over.

1. Shock: IMU z acceleration through a 40-tap FIR that removes 0-10 Hz (gravity and the suspension's
   oscillation; :data:`LABEL_FILTER`, designed and applied by :mod:`learn2drive.shock`).
2. Events: the route cut into consecutive windows of ``event_length`` metres of rear-axle travel; an
   event's shock is the largest |filtered z acceleration| while the rear axle is in the window (plus
   ``lag`` seconds for the body to answer), its speed the mean speed there, and shock / speed its
   ruggedness coefficient (3.6.2).
3. Patches: for each rear wheel, the laser points within ``radius`` (about 30 cm) of where that
   wheel passed during the event, measured before the event began (``tau < t_start - lead``). Each
   point is ``[x, y, z, tau, roll_rate, pitch_rate]`` (eq. 3.1), the rates being derivatives of the
   estimated roll and pitch at tau.

The rear axle is the pose's position (the IMU sits above it, as on Stanley); the wheels are half a
track to either side. Skips are counted in :attr:`TerrainDataset.skipped`: NaN laser points,
events slower than ``min_speed`` (shock / speed is undefined at rest), events without shock (IMU
gaps) and events whose patch has fewer than 2 points (nothing to compare).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from learn2drive.errors import DataFormatError, MissingStreamError, ParameterError, TimestampError
from learn2drive.io import MILE, Drive, FrameStream, TimeSeries
from learn2drive.progress import Progress
from learn2drive.shock import MIN_SPEED, FilterSpec, extract_shock
from learn2drive.terrain.dataset import TerrainDataset

#: Thesis 3.6.1: a 40-tap FIR removing 0-10 Hz. An even-length linear-phase FIR is zero at Nyquist,
#: so it is a 10-45 Hz band-pass at 100 Hz (45 Hz = the shock module's 0.9 x Nyquist edge), DC
#: nulled.
LABEL_FILTER = FilterSpec("fir", 10.0, 45.0, taps=40, dc_null=True)

#: Resolution of the wheel tracks the laser points are matched against, m.
TRACK_STEP = 0.05


@dataclasses.dataclass(frozen=True)
class LabelConfig:
    """Labelling settings; :data:`THESIS_LABELS` is the thesis's."""

    radius: float = 0.30  # points within this of a rear wheel's track (m)
    event_length: float = 1.5  # m of rear-axle travel per event
    lag: float = 0.0  # s after the window in which the body's answer still counts
    lead: float = 0.0  # points must be seen at least this long before the event starts (s)
    track: float | None = None  # rear track (m); None: the drive's meta, else 1.65 m
    min_speed: float = MIN_SPEED  # slower events are skipped (m/s)
    min_shock: float = (
        0.0  # events with less shock are dropped (m/s^2; thesis events start at 0.02 G)
    )
    filter: FilterSpec = LABEL_FILTER

    def validate(self) -> None:
        for name in ("radius", "event_length"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("lag", "lead", "min_speed", "min_shock"):
            if not getattr(self, name) >= 0:
                raise ParameterError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.track is not None and not self.track > 0:
            raise ParameterError(f"track must be > 0 m, got {self.track}")


THESIS_LABELS = LabelConfig()
DEFAULT_TRACK = 1.65


def _pose_stream(drive: Drive) -> TimeSeries:
    for s in drive.of_kind("odometry").values():
        if isinstance(s, TimeSeries) and "position" in s and "rpy" in s:
            return s
    have = ", ".join(f"{n} ({s.kind})" for n, s in drive.streams.items()) or "none"
    raise MissingStreamError(
        f"drive {drive.name!r} has no pose (odometry with position and rpy); it has {have}"
    )


def laser_streams(drive: Drive) -> dict[str, FrameStream]:
    """The drive's point streams, in name order (their index is the laser id)."""
    found = {
        n: s
        for n, s in sorted(drive.streams.items())
        if s.kind == "points" and isinstance(s, FrameStream)
    }
    if not found:
        have = ", ".join(f"{n} ({s.kind})" for n, s in drive.streams.items()) or "none"
        raise MissingStreamError(
            f"drive {drive.name!r} has no laser points (a points stream); it has {have}"
        )
    return found


def _check_clocks(name: str, stream, pose: TimeSeries, imu: TimeSeries) -> None:
    """Refuse streams that cannot share the pose's clock: less than half their stamps in its
    span."""
    lo, hi = pose.t[0] - 1.0, pose.t[-1] + 1.0
    for label, s in ((name, stream), (f"{imu.source or 'imu'}", imu)):
        inside = np.mean((s.t >= lo) & (s.t <= hi)) if len(s.t) else 1.0
        if inside < 0.5:
            raise TimestampError(
                s.source or label,
                f"{label} spans t={s.t[0]:.3f}..{s.t[-1]:.3f} s but the pose "
                f"spans {pose.t[0]:.3f}..{pose.t[-1]:.3f} s: the streams are on different clocks "
                f"(only {100 * inside:.0f} % of {label}'s stamps fall inside)",
                where=f"first stamp t={s.t[0]:.6f}",
            )


@dataclasses.dataclass
class _Tracks:
    """Both rear wheels' tracks sampled every TRACK_STEP m, with the event each sample belongs
    to, and the cells of a grid of side ``cell`` within one cell of a sample (sorted keys)."""

    xy: np.ndarray  # (2, M, 2)
    event: np.ndarray  # (M,)
    trees: tuple
    cell: float
    cells: np.ndarray

    def maybe_near(self, xy: np.ndarray) -> np.ndarray:
        """Which points may lie within ``cell / 2`` of a sample of either track: every one that
        does (its grid cell is within one of the sample's), and few others, so that the k-d tree
        queries see a tenth of a laser's points or less."""
        keys = _cell_keys(xy, self.cell)
        at = np.minimum(np.searchsorted(self.cells, keys), len(self.cells) - 1)
        return self.cells[at] == keys


#: Grid cells are keyed ``ix * _CELL_ROW + iy``; indices are clipped to +-_CELL_CLIP (a 0.2 m cell
#: spans +-100,000 km), so keys never collide or overflow.
_CELL_ROW = 2**32
_CELL_CLIP = 2**30


def _cell_keys(xy: np.ndarray, cell: float) -> np.ndarray:
    ij = np.clip(np.floor(xy / cell), -_CELL_CLIP, _CELL_CLIP).astype(np.int64)
    return ij[:, 0] * _CELL_ROW + ij[:, 1]


def _wheel_tracks(t_grid, pose: TimeSeries, half_track: float, event_of, radius: float) -> _Tracks:
    at = pose.at(t_grid, ["position", "rpy"])
    yaw = at["rpy"][:, 2]
    left = np.column_stack([-np.sin(yaw), np.cos(yaw)])
    centre = at["position"][:, :2]
    xy = np.stack([centre + half_track * left, centre - half_track * left])
    # a point within radius of a sample differs from it by at most half a cell (2 radius) in x and
    # in y, so their cells' indices differ by at most 1 even after rounding
    cell = 2.0 * radius
    base = np.unique(_cell_keys(xy.reshape(-1, 2), cell))
    around = [base + dx * _CELL_ROW + dy for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    return _Tracks(
        xy, event_of, (cKDTree(xy[0]), cKDTree(xy[1])), cell, np.unique(np.concatenate(around))
    )


def label_drive(
    drive: Drive, config: LabelConfig = THESIS_LABELS, *, progress: Progress | None = None
) -> TerrainDataset:
    """Label ``drive`` (IMU, pose and laser points on one clock) into a :class:`TerrainDataset`.

    ``progress`` is called as ``progress(done, total)`` over the laser frames.
    """
    config.validate()
    imu = drive.first("imu")
    pose = _pose_stream(drive)
    lasers = laser_streams(drive)
    for name, stream in lasers.items():
        _check_clocks(name, stream, pose, imu)
    skipped = {
        "nan_points": 0,
        "slow_events": 0,
        "no_shock_events": 0,
        "small_patch_events": 0,
        "weak_events": 0,
    }

    shock = extract_shock(
        drive, preset=config.filter, imu=next(n for n, s in drive.streams.items() if s is imu)
    )
    ok = np.isfinite(shock.distance)
    if ok.sum() < 2:
        raise DataFormatError(shock.source, "the pose covers fewer than two IMU samples")
    d0 = float(np.nanmin(shock.distance))
    event_of_sample = np.full(len(shock), -1, np.int64)
    event_of_sample[ok] = ((shock.distance[ok] - d0) // config.event_length).astype(np.int64)
    n_events = int(event_of_sample.max()) + 1

    # per event: time span, peak |shock| over the span plus lag, mean speed, position
    first = np.full(n_events, len(shock), np.int64)
    last = np.full(n_events, -1, np.int64)
    idx = np.flatnonzero(ok)
    np.minimum.at(first, event_of_sample[idx], idx)
    np.maximum.at(last, event_of_sample[idx], idx)
    first[last < 0] = -1
    t_start = np.where(first >= 0, shock.t[np.maximum(first, 0)], np.nan)
    lag_n = int(round(config.lag * shock.fs))
    abs_shock = np.abs(shock.shock)
    peak = np.full(n_events, np.nan)
    speed = np.full(n_events, np.nan)
    for e in range(n_events):
        if first[e] < 0:
            continue
        seg = abs_shock[first[e] : last[e] + 1 + lag_n]
        peak[e] = np.max(seg) if np.isfinite(seg).all() else np.nan
        speed[e] = np.nanmean(shock.speed[first[e] : last[e] + 1])
    position = np.full((n_events, 2), np.nan)
    if shock.xy is not None:
        position[first >= 0] = shock.xy[first[first >= 0]]

    # wheel tracks on a fine distance grid, each sample tagged with its event
    dist = np.maximum.accumulate(np.where(ok, shock.distance, -np.inf))
    grid = np.arange(d0, float(dist[-1]), TRACK_STEP)
    inc = np.r_[True, np.diff(dist[ok]) > 0]
    t_grid = np.interp(grid, dist[ok][inc], shock.t[ok][inc])
    grid_event = ((grid - d0) // config.event_length).astype(np.int64)
    sim_vehicle = getattr(drive.meta.get("config"), "vehicle", None)  # the simulator's geometry
    track = (
        config.track
        or drive.meta.get("track_m")
        or getattr(sim_vehicle, "track_m", None)
        or DEFAULT_TRACK
    )
    tracks = _wheel_tracks(t_grid, pose, 0.5 * float(track), grid_event, config.radius)

    # laser points near either track, seen before their event began
    rates = _rpy_rates(pose)
    kept = [[] for _ in range(6)]  # event, wheel, xyz, tau, laser, range to the car
    total = sum(len(s) for s in lasers.values())
    done = 0
    n_points = 0

    def match(xyz, tau, laser_id):
        # only the points that may be near a track are queried (the others find nothing)
        maybe = tracks.maybe_near(xyz[:, :2])
        xyz, tau = xyz[maybe], tau[maybe]
        for wheel in (0, 1):
            dist_w, j = tracks.trees[wheel].query(
                xyz[:, :2], distance_upper_bound=config.radius, workers=-1
            )
            near = np.flatnonzero(np.isfinite(dist_w))
            if not len(near):
                continue
            e = tracks.event[j[near]]
            before = tau[near] < t_start[e] - config.lead
            sel = near[before]
            kept[0].append(e[before])
            kept[1].append(np.full(len(sel), wheel, np.int8))
            kept[2].append(xyz[sel])
            kept[3].append(tau[sel])
            kept[4].append(np.full(len(sel), laser_id, np.int16))
            car = pose.at(tau[sel], ["position"])["position"][:, :2]
            kept[5].append(np.hypot(*(xyz[sel, :2] - car).T))

    for laser_id, (name, stream) in enumerate(lasers.items()):
        # frames are gathered as they come and checked a batch at a time (one frame is ~100 points)
        batch_xyz, batch_t, batch_n = [], [], 0
        for i, frame in enumerate(stream):
            done += 1
            if progress is not None and (done % 1000 == 0 or done == total):
                progress(done, total)
            if len(frame):
                xyz = np.asarray(frame.xyz).reshape(-1, 3)
                m, tau = len(xyz), frame.t
                if np.shape(tau) != (m,):
                    tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), (m,))
                batch_xyz.append(xyz)
                batch_t.append(tau)
                batch_n += m
            if batch_n and (batch_n >= 200_000 or i == len(stream) - 1):
                xyz = np.concatenate(batch_xyz).astype(np.float64, copy=False)
                tau = np.concatenate(batch_t).astype(np.float64, copy=False)
                n_points += len(xyz)
                good = np.isfinite(xyz).all(axis=1) & np.isfinite(tau)
                skipped["nan_points"] += int((~good).sum())
                if good.any():
                    match(xyz[good], tau[good], laser_id)
                batch_xyz, batch_t, batch_n = [], [], 0
    if n_points == 0:
        raise DataFormatError(drive.name, f"the laser stream(s) {', '.join(lasers)} hold no points")
    if not kept[0]:
        raise DataFormatError(
            drive.name,
            f"no laser point lies within {config.radius} m of a rear wheel's track "
            "before the wheel got there",
        )
    e_pt, w_pt, xyz_pt, tau_pt, laser_pt, range_pt = (np.concatenate(k) for k in kept)

    # which events survive
    counts = np.zeros((n_events, 2), np.int64)
    np.add.at(counts, (e_pt, w_pt), 1)
    slow = ~(speed > config.min_speed)
    no_shock = ~np.isfinite(peak) & ~slow
    weak = ~slow & ~no_shock & (peak < config.min_shock)
    small = ~slow & ~no_shock & ~weak & (counts.min(axis=1) < 2)
    valid = first >= 0
    skipped["slow_events"] = int((slow & valid).sum())
    skipped["no_shock_events"] = int((no_shock & valid).sum())
    skipped["weak_events"] = int((weak & valid).sum())
    skipped["small_patch_events"] = int((small & valid).sum())
    keep_event = valid & ~slow & ~no_shock & ~weak & ~small
    new_id = np.cumsum(keep_event) - 1

    sel = keep_event[e_pt]
    order = np.lexsort((tau_pt[sel], w_pt[sel], new_id[e_pt[sel]]))
    e_s, w_s = new_id[e_pt[sel]][order], w_pt[sel][order]
    tau_s = tau_pt[sel][order]
    pts = np.column_stack([xyz_pt[sel][order], tau_s, rates(tau_s)])
    n_kept = int(keep_event.sum())
    if not n_kept:  # nothing to learn from: say why rather than make an empty dataset
        raise DataFormatError(
            drive.meta.get("source", drive.name),
            f"no event could be labelled (patch radius {config.radius} m, events of "
            f"{config.event_length} m); skipped {skipped}",
            where=f"drive {drive.name}",
        )
    per_patch = np.bincount(2 * e_s + w_s, minlength=2 * n_kept)
    range_s, laser_s = range_pt[sel][order], laser_pt[sel][order]
    mean_range = {int(k): float(range_s[laser_s == k].mean()) for k in np.unique(laser_s)}
    meta = {
        "source": drive.name,
        "lasers": list(lasers),
        "laser_mean_range_m": mean_range,
        "closest_laser": min(mean_range, key=mean_range.get),
        "radius_m": config.radius,
        "event_length_m": config.event_length,
        "track_m": float(track),
        "lag_s": config.lag,
        "filter": dataclasses.asdict(config.filter),
        "distance_m": [d0, float(dist[-1])],
        "miles": float((dist[-1] - d0) / MILE),
        "points_seen": int(n_points),
    }
    for key in ("route", "seed"):
        if key in drive.meta and isinstance(drive.meta[key], (str, int, float)):
            meta[key] = drive.meta[key]
    k = keep_event
    return TerrainDataset(
        points=pts,
        offsets=np.r_[0, np.cumsum(per_patch)],
        laser=laser_s,
        t=t_start[k],
        shock=peak[k],
        speed=speed[k],
        ruggedness=peak[k] / speed[k],
        distance=d0 + config.event_length * np.flatnonzero(k),
        position=position[k],
        skipped=skipped,
        meta=meta,
    )


def _rpy_rates(pose: TimeSeries):
    """A function of time giving the derivatives of estimated roll and pitch (rad/s)."""
    rpy = np.unwrap(pose["rpy"][:, :2].astype(np.float64), axis=0)
    if len(pose.t) < 2:
        raise DataFormatError(pose.source or "pose", "one pose sample has no roll or pitch rate")
    d = np.column_stack([np.gradient(rpy[:, i], pose.t) for i in (0, 1)])
    return lambda tau: np.column_stack(
        [np.interp(tau, pose.t, d[:, 0]), np.interp(tau, pose.t, d[:, 1])]
    )
