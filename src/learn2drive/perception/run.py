"""A learned bundle run as the sensors speak: every message in time order, strictly causally.

:meth:`Perception.load` reads a bundle (:func:`learn2drive.perception.bundle.load_bundle`);
:meth:`Perception.bind` looks at a log's streams and says which parts it can feed (the others are
skipped, with the reason); then each message goes through :meth:`Perception.step` (a caller with its
own loop, such as a ROS node, calls exactly this) or the whole log through :meth:`Perception.run`.
An output at time t uses only messages at or before t: at equal times speed, limit and pose come
before the IMU, the IMU before the lasers.

What comes out (:class:`Output`, topic names in :data:`TOPICS`):

* speed part (thesis ch. 2): the shock, the IMU's vertical acceleration through the speed part's FIR
  run causally (it lags the road by the filter's group delay), and the reactive speed command of
  the bundle's planner (:func:`learn2drive.speed.model.planner_step`, the compiled step its offline
  :meth:`~learn2drive.speed.VelocityPlanner.plan` runs too), with the logged speed limit;
* terrain part (ch. 3): the route is cut into the bundle's events, fixed windows of distance
  driven along the odometry path, as the labeller cuts them. Each laser point ahead on either rear
  wheel's predicted track (straight ahead from the latest pose, half a track to either side, up to
  ``horizon_m``) goes once, as it arrives, into its wheel's patch of the event at its route
  position (a patch keeps its newest ``max_patch_points``). An event is scored by the classifier's
  ``decision_function`` once both its patches hold 2 points, and again whenever the points added
  since are as many as it was last scored on (its score is refined a few times as its patches
  fill, so a scan costs what its new points cost). The scan's points carry their event's latest
  score (``roughness``, NaN off the tracks or not yet scored), a rolling grid in the odometry frame
  keeps the latest score of each cell, and the proactive speed command (3.8.2: the planner with
  the prediction, not the shock felt, triggering the slow-down) is the limit capped to arrive at
  every scored event ahead at the speed the planner would hold for the ruggedness its score
  predicts (:mod:`learn2drive.perception.proactive`: the fit and the one
  operating choice, made on the bundle's training drive), braking no harder than
  :class:`learn2drive.speed.Vehicle` can; an event is forgotten, and its cap lifted, once the rear
  axle has passed it;
* camera part (ch. 5): car detections on each camera image
  (:mod:`learn2drive.perception.detect`);
* diagnostics once a second of log time: messages, messages skipped for NaN values, per-message
  latency (wall clock, so not reproducible), the parts skipped.

A message with a NaN value is skipped and counted (a laser scan drops its non-finite points, counted
too); nothing in a message crashes the run.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import numba
import numpy as np
from numba import njit

from learn2drive.errors import MissingStreamError, ParameterError
from learn2drive.io import Drive, FrameStream, TimeSeries
from learn2drive.speed.model import planner_step
from learn2drive.speed.replay import Vehicle
from learn2drive.terrain.dataset import TerrainDataset

#: Output topics and their ROS 2 message types (all standard: Foxglove needs no custom schema).
TOPICS: dict[str, str] = {
    "/perception/shock": "std_msgs/msg/Float64",
    "/perception/speed/reactive": "geometry_msgs/msg/TwistStamped",
    "/perception/speed/proactive": "geometry_msgs/msg/TwistStamped",
    "/perception/terrain/scan": "sensor_msgs/msg/PointCloud2",
    "/perception/terrain/grid": "nav_msgs/msg/OccupancyGrid",
    "/perception/camera/detections": "vision_msgs/msg/Detection2DArray",
    "/perception/camera/boxes": "visualization_msgs/msg/ImageMarker",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
#: IMU samples whose median step sets the shock filter's sample rate (before it: shock 0).
RATE_SAMPLES = 10
#: A gap between IMU samples longer than this many periods restarts the shock filter.
GAP_FACTOR = 1.5


@dataclasses.dataclass(frozen=True)
class Output:
    """One output: log time ``t`` (s), its topic (:data:`TOPICS`) and value (a float for shock and
    speeds; a dict for scans, grids and diagnostics)."""

    t: float
    topic: str
    value: object


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """How far ahead the terrain is scored, how many points a patch keeps, the grid, the
    diagnostics."""

    horizon_m: float = 30.0  # laser points up to this far ahead of the rear axle are placed
    max_patch_points: int = 100  # a patch keeps (and is scored on) its newest points, this many
    grid_resolution_m: float = 0.5
    grid_size_m: float = 40.0  # side of the square grid around the car
    grid_period_s: float = 0.2  # a grid at most this often (log time)
    diagnostics_period_s: float = 1.0
    # the score above which an event slows the proactive command; None: chosen on the bundle's own
    # training drive (learn2drive.perception.proactive.choose_threshold)
    proactive_threshold: float | None = None

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "proactive_threshold":
                if v is not None and math.isnan(v):
                    raise ParameterError("proactive_threshold must be a number or None, got nan")
                continue
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"{f.name} must be a positive number, got {v}")


# -- the causal shock: one compiled step for a live stream and for a whole recording
# ----------------
@njit(cache=True, nogil=True)
def shock_step(buf, n, x, taps):
    """Push sample ``x`` into the ring ``buf`` holding the ``n`` samples seen so far; return the FIR
    output over the newest ``len(taps)`` samples (0 until there are that many)."""
    m = len(taps)
    buf[n % m] = x
    n += 1
    if n < m:
        return 0.0
    s = 0.0
    for k in range(m):
        s += taps[k] * buf[(n - 1 - k) % m]
    return s


@njit(cache=True, nogil=True)
def _causal_fir(x, restart, taps, out):
    buf = np.zeros(len(taps))
    n = 0
    for i in range(len(x)):
        if restart[i]:
            n = 0
        out[i] = shock_step(buf, n, x[i], taps)
        n += 1
    return out


def shock_filter(preset: str, t) -> tuple[np.ndarray, float]:
    """The FIR taps of the speed part's ``preset`` at the rate of the first :data:`RATE_SAMPLES`
    times ``t``, and that rate (Hz). A filter that is not an FIR cannot run causally: refused."""
    from learn2drive.shock import BandClippedWarning, design

    fs = 1.0 / float(np.median(np.diff(np.asarray(t[:RATE_SAMPLES], dtype=np.float64))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BandClippedWarning)
        bandpass = design(preset, fs)
    if bandpass.taps is None:
        raise ParameterError(f"shock filter {preset!r} is not an FIR: it cannot run causally")
    return np.ascontiguousarray(bandpass.taps, dtype=np.float64), fs


def causal_shock(t, accel_z, preset: str = "thesis") -> np.ndarray:
    """The shock :meth:`Perception.step` gives at every sample of a whole recording (offline): 0 for
    the first :data:`RATE_SAMPLES` samples and until the filter is full, restarted after a gap."""
    t = np.asarray(t, dtype=np.float64)
    x = np.ascontiguousarray(accel_z, dtype=np.float64)
    out = np.zeros(len(x))
    if len(x) <= RATE_SAMPLES:
        return out
    taps, fs = shock_filter(preset, t)
    dt = np.diff(t[RATE_SAMPLES - 1 :])
    restart = np.r_[False, dt[1:] > GAP_FACTOR / fs]
    _causal_fir(x[RATE_SAMPLES:], restart, taps, out[RATE_SAMPLES:])
    return out


@njit(cache=True, nogil=True)
def place_points(xyz, tau, pose, rates, route, geometry):
    """Where a scan's points fall, from the rear axle at ``pose`` = (x, y, cos yaw, sin yaw) having
    driven ``route`` m: ``(ahead, points, keys, index, bad)``. ``ahead`` (float32) holds the finite
    points in front of the axle; ``points`` (``[x, y, z, tau, roll rate, pitch rate]``, the
    ``rates`` now) those of them within ``radius`` of a wheel's straight track (``half`` a track to
    its side) and less than ``horizon`` ahead, ``keys`` their patch ``2 k + wheel`` (0 left, 1
    right) in event ``k`` = route position // ``length``, ``index`` their rows in ``ahead``;
    ``bad`` counts the points with a non-finite value."""
    x0, y0, c, s = pose
    half, radius, horizon, length = geometry
    n = len(xyz)
    ahead = np.empty((n, 3), np.float32)
    points = np.empty((n, 6))
    keys = np.empty(n, np.int64)
    index = np.empty(n, np.int64)
    bad = n_ahead = n_on = 0
    for i in range(n):
        x, y, z, t = float(xyz[i, 0]), float(xyz[i, 1]), float(xyz[i, 2]), float(tau[i])
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z) and np.isfinite(t)):
            bad += 1
            continue
        dx, dy = x - x0, y - y0
        along, left = dx * c + dy * s, -dx * s + dy * c
        if not along > 0:
            continue
        ahead[n_ahead, 0], ahead[n_ahead, 1], ahead[n_ahead, 2] = x, y, z
        if along < horizon:
            wheel = 0 if abs(left - half) <= radius else 1 if abs(left + half) <= radius else -1
            if wheel >= 0:
                points[n_on, 0], points[n_on, 1], points[n_on, 2], points[n_on, 3] = x, y, z, t
                points[n_on, 4], points[n_on, 5] = rates[0], rates[1]
                keys[n_on] = 2 * int(math.floor((route + along) / length)) + wheel
                index[n_on] = n_ahead
                n_on += 1
        n_ahead += 1
    return ahead[:n_ahead], points[:n_on], keys[:n_on], index[:n_on], bad


# -- streams of a log
# --------------------------------------------------------------------------------
@dataclasses.dataclass
class Roles:
    """Which stream of the log feeds what (None: the log has none)."""

    imu: str | None = None
    speed: str | None = None
    limit: str | None = None
    pose: str | None = None
    lasers: tuple[str, ...] = ()

    @classmethod
    def of(cls, drive: Drive) -> Roles:
        from learn2drive.perception.speed import speed_source

        series = {n: s for n, s in drive.streams.items() if isinstance(s, TimeSeries)}
        imu = next((n for n, s in series.items() if s.kind == "imu" and "accel" in s), None)
        limit = next((n for n, s in series.items() if "speed_limit" in s), None)
        pose = next(
            (
                n
                for n, s in series.items()
                if s.kind == "odometry" and "position" in s and "rpy" in s
            ),
            None,
        )
        lasers = tuple(
            n for n, s in drive.streams.items() if isinstance(s, FrameStream) and s.kind == "points"
        )
        return cls(imu, speed_source(drive), limit, pose, lasers)

    def rank(self, name: str) -> int:
        """Order of streams at equal times: speed, limit and pose first, then IMU, then lasers."""
        if name in self.lasers:
            return 2
        return 1 if name == self.imu else 0


def messages(
    drive: Drive, roles: Roles, cameras: tuple[str, ...] = ()
) -> Iterator[tuple[float, str, object]]:
    """``(t, stream, message)`` of the streams ``roles`` names and the image streams ``cameras``,
    in time order (ties by :meth:`Roles.rank`, images last); a time-series message is a dict of its
    fields' values at that sample."""
    used = [roles.imu, roles.speed, roles.limit, roles.pose, *roles.lasers, *cameras]
    names = [n for n in dict.fromkeys(used) if n is not None]

    def series(s: TimeSeries):
        fields = {f: np.asarray(s[f]) for f in s.fields}
        cols = {f: v.tolist() if v.ndim == 1 else v for f, v in fields.items()}
        for i in range(len(s.t)):
            yield {f: v[i] for f, v in cols.items()}

    streams = [drive[n] for n in names]
    sources = [iter(s) if isinstance(s, FrameStream) else series(s) for s in streams]
    # one stable sort of every stamp by (t, rank, stream) gives the merged order
    t = np.concatenate([np.asarray(s.t, np.float64) for s in streams]) if streams else np.zeros(0)
    which = np.concatenate([np.full(len(s.t), k, np.int64) for k, s in enumerate(streams)])
    ranks = [3 if n in cameras else roles.rank(n) for n in names]  # images last at equal times
    rank = np.asarray(ranks, np.int64)[which] if streams else which
    order = np.lexsort((which, rank, t))
    for t_i, k in zip(t[order].tolist(), which[order].tolist()):
        yield t_i, names[k], next(sources[k])


def _finite(msg: dict) -> bool:
    for v in msg.values():
        if isinstance(v, float):  # numpy's float64 too
            if not math.isfinite(v):
                return False
            continue
        a = np.asarray(v)
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            return False
    return True


# -- the running system
# ------------------------------------------------------------------------------
class Perception:
    """The parts of a bundle, running on a log's messages. Build with :meth:`load`."""

    def __init__(self, bundle, settings: RunSettings = RunSettings()):
        settings.validate()
        self.bundle = bundle
        self.settings = settings
        self.roles: Roles | None = None
        self.skipped: dict[str, str] = {}
        self._camera = None
        self.operating = None  # the proactive operating point (proactive.OperatingPoint)
        self._knots = None  # the ruggedness each score predicts (proactive.ruggedness_by_score)

    @classmethod
    def load(cls, folder, settings: RunSettings = RunSettings()) -> Perception:
        """The bundle in ``folder`` (refused with a :class:`~learn2drive.errors.DataFormatError`
        when damaged or of a newer format)."""
        from learn2drive.perception.bundle import load_bundle

        return cls(load_bundle(Path(folder)), settings)

    # -- binding to a log -------------------------------------------------------------------------
    def bind(self, drive: Drive) -> dict[str, str]:
        """Look at ``drive``'s streams (not their data), choose what feeds each part, reset all
        state; return the parts skipped, with why (also in :attr:`skipped`)."""
        from learn2drive.perception.logs import streams_text

        roles = Roles.of(drive)
        have = streams_text(drive)
        skipped = {}
        for name in ("speed", "terrain"):
            if name not in self.bundle.parts:
                why = self.bundle.skipped.get(name, "the bundle has no such part")
                skipped[name] = f"not in the bundle ({why})"
        if "speed" not in skipped:
            if roles.imu is None:
                skipped["speed"] = f"no IMU stream; the log has {have}"
            elif roles.speed is None:
                skipped["speed"] = f"no speed stream (or odometry with speed); the log has {have}"
        if "terrain" not in skipped:
            if not roles.lasers:
                skipped["terrain"] = f"no laser stream; the log has {have}"
            elif roles.pose is None:
                skipped["terrain"] = f"no pose (odometry with position and rpy); the log has {have}"
        if "speed" in skipped or "terrain" in skipped:
            skipped["proactive"] = "needs both the speed and the terrain part"
        # the camera part (perception/detect.py) binds itself
        from learn2drive.perception.detect import camera_part

        camera, why = camera_part(self.bundle, drive)
        if why is not None:
            skipped["camera"] = why
        if all(p in skipped for p in ("speed", "terrain", "camera")):
            raise MissingStreamError(
                f"{drive.name}: nothing to run: speed: {skipped['speed']}; "
                f"terrain: {skipped['terrain']}; camera: {skipped['camera']}"
            )
        self.roles, self.skipped = roles, skipped
        self._reset()
        self._camera = camera
        return dict(skipped)

    def _reset(self) -> None:
        self.counts: dict[str, int] = {}
        self.nan_skipped: dict[str, int] = {}
        self.nan_points = 0
        self.latency: dict[str, list[float]] = {}
        self._window: dict[str, list[float]] = {}
        self._next_diag = None
        self._speed = 0.0  # no speed reading yet: the planner learns nothing from shock
        self._limit = None
        self._pose = None  # (t, position, rpy) of the latest pose
        self._route = 0.0  # m driven along the odometry path since the first pose
        self._rates = np.zeros(2)
        self._cap = math.inf
        self._reactive = None
        self._next_grid = None
        if "speed" not in self.skipped:
            model = self.bundle.parts["speed"].model
            self._preset = self.bundle.settings.get("speed", {}).get("preset", "thesis")
            self._planner = model.planner
            self._pair = model.planner.pair
            limits = [np.asarray(tr.limit, float) for tr in model.traces]
            known = np.concatenate([x[np.isfinite(x)] for x in limits]) if limits else []
            self._stand_in = float(np.max(known)) if len(known) else math.inf
            self._imu_t: list[float] = []
            self._taps = None
            self._buf = None
            self._n = 0
            self._v = math.inf
            self._v_pro = math.inf
            self._t_imu = None
        if "terrain" not in self.skipped:
            self._terrain_setup()
        self._cells: dict[tuple[int, int], float] = {}

    def _terrain_setup(self) -> None:
        model = self.bundle.parts["terrain"].model
        self._clf = model.models["self-supervised"]
        meta = model.train.meta
        self._radius = float(meta.get("radius_m", 0.30))
        self._event = float(meta.get("event_length_m", 1.5))
        self._half = 0.5 * float(meta.get("track_m", 1.65))
        self._mu = float(self._clf._mu())
        vehicle = Vehicle()
        self._decel = vehicle.down / vehicle.step_s  # the proactive cap's braking, m/s^2
        if "proactive" not in self.skipped:
            self._proactive_setup(model)
        self._patches: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # 2 k + wheel: points, laser
        self._scores: dict[int, float] = {}  # event k: its latest score
        self._growth: dict[int, list[int]] = {}  # event k: [points scored on, points added since]
        self._predicted: dict[int, float] = {}  # event k: the ruggedness its latest score predicts
        self._passed = 0  # events before this one are behind the rear axle

    def _proactive_setup(self, model) -> None:
        """The ruggedness each score predicts and the threshold (perception/proactive.py), both from
        the bundle's training drive; the threshold chosen once per bundle unless the settings give
        it."""
        from learn2drive.perception import proactive

        if self._knots is None:
            self._knots = proactive.ruggedness_by_score(self._clf, proactive.held_out(model))
        if self.operating is not None:
            return
        given = self.settings.proactive_threshold
        if given is None:
            self.operating = self.operating_point()
        else:
            note = "given in the run settings"
            self.operating = proactive.OperatingPoint(
                "threshold", float(given), [], 0.0, 0, note=note
            )

    def operating_point(self):
        """The proactive threshold and gain chosen on the bundle's training drive under this
        perception's settings (its horizon and patch size: the causal replay of
        :func:`~learn2drive.perception.proactive.choose_for_bundle`); what :meth:`bind` takes
        unless the settings give a threshold."""
        from learn2drive.perception import proactive

        return proactive.choose_for_bundle(
            self.bundle,
            knots=self._knots,
            leads=proactive.leads_to(self.settings.horizon_m),
            max_patch_points=self.settings.max_patch_points,
        )

    # -- one message ------------------------------------------------------------------------------
    def step(self, stream: str, t: float, message) -> list[Output]:
        """Take one message of ``stream`` at time ``t`` (a dict of field values for a time series,
        a :class:`~learn2drive.io.PointCloud` for a laser) and return what it produced."""
        if self.roles is None:
            raise ParameterError("bind(drive) the perception to a log before step()")
        start = time.perf_counter()
        t = float(t)
        out = self._diagnostics(t)
        r = self.roles
        self.counts[stream] = self.counts.get(stream, 0) + 1
        camera = self._camera is not None and stream in self._camera.streams
        if camera:  # the camera part: perception/detect.py
            made = self._camera.step(stream, t, message)
            if made is None:
                self.nan_skipped[stream] = self.nan_skipped.get(stream, 0) + 1
            out += [Output(t, topic, v) for topic, v in made or ()]
        if stream in r.lasers:
            out += self._scan(stream, t, message)
        elif camera:
            pass  # an image is the camera part's alone
        elif not _finite(message):
            self.nan_skipped[stream] = self.nan_skipped.get(stream, 0) + 1
        else:
            if stream == r.speed:
                self._speed = float(message["speed"])
            if stream == r.limit:
                self._limit = float(message["speed_limit"])
            if stream == r.pose:
                self._take_pose(t, message)
            if stream == r.imu and "speed" not in self.skipped:
                out += self._imu(t, message)
        took = time.perf_counter() - start
        self.latency.setdefault(stream, []).append(took)
        self._window.setdefault(stream, []).append(took)
        return out

    def run(self, drive: Drive) -> Iterator[Output]:
        """Every output over ``drive``, in time order (binds first)."""
        self.bind(drive)
        cameras = (self._camera.images,) if self._camera is not None else ()
        for t, stream, msg in messages(drive, self.roles, cameras):
            yield from self.step(stream, t, msg)

    # -- speed ------------------------------------------------------------------------------------
    def limit_now(self) -> float:
        return self._limit if self._limit is not None else self._stand_in

    def _imu(self, t: float, message) -> list[Output]:
        accel_z = float(np.asarray(message["accel"], dtype=np.float64).reshape(-1)[2])
        shock = 0.0
        if self._taps is None:
            self._imu_t.append(t)
            if len(self._imu_t) == RATE_SAMPLES:
                self._taps, self._fs = shock_filter(self._preset, self._imu_t)
                self._buf = np.zeros(len(self._taps))
        else:
            if t - self._t_imu > GAP_FACTOR / self._fs:
                self._n = 0
            shock = float(shock_step(self._buf, self._n, accel_z, self._taps))
            self._n += 1
        dt = 0.0 if self._t_imu is None else t - self._t_imu
        self._t_imu = t
        p, (alpha, beta), limit = self._planner, self._pair, self.limit_now()
        args = (self._speed, limit, dt, alpha, beta, p.floor, p.min_speed, True)
        self._v = float(planner_step(self._v, shock, *args))
        self._reactive = self._v
        out = [
            Output(t, "/perception/shock", shock),
            Output(t, "/perception/speed/reactive", self._v),
        ]
        if "proactive" not in self.skipped:
            self._v_pro = min(limit, self._cap)
            out.append(Output(t, "/perception/speed/proactive", self._v_pro))
        return out

    # -- terrain ----------------------------------------------------------------------------------
    def _take_pose(self, t: float, message) -> None:
        pos = np.asarray(message["position"], dtype=np.float64).reshape(3)
        rpy = np.asarray(message["rpy"], dtype=np.float64).reshape(3)
        if self._pose is not None:
            _, last, last_rpy = self._pose
            self._route += math.hypot(pos[0] - last[0], pos[1] - last[1])
            if t > self._pose[0]:
                d = (rpy[:2] - last_rpy[:2] + math.pi) % (2 * math.pi) - math.pi
                self._rates = d / (t - self._pose[0])
        self._pose = (t, pos, rpy)

    def _scan(self, stream: str, t: float, cloud) -> list[Output]:
        if "terrain" in self.skipped:
            return []
        xyz = np.asarray(cloud.xyz).reshape(-1, 3)
        tau = np.asarray(cloud.t, dtype=np.float64)
        if tau.shape != (len(xyz),):
            tau = np.broadcast_to(tau, (len(xyz),))
        if self._pose is None:
            bad = int((~(np.isfinite(xyz).all(axis=1) & np.isfinite(tau))).sum())
        else:
            _, pos, rpy = self._pose
            ahead, pts, keys, index, bad = place_points(
                xyz,
                tau,
                (pos[0], pos[1], math.cos(rpy[2]), math.sin(rpy[2])),
                self._rates,
                self._route,
                (self._half, self._radius, self.settings.horizon_m, self._event),
            )
        if bad:
            self.nan_points += bad
            if bad == len(xyz):
                self.nan_skipped[stream] = self.nan_skipped.get(stream, 0) + 1
                return []
        if self._pose is None:
            return []
        st = self.settings
        rough = np.full(len(ahead), np.nan, np.float32)
        scores, data = np.zeros(0), None
        if len(keys):
            touched = self._add(keys, pts, self.roles.lasers.index(stream))
            scores, data = self._rescore(touched)
            known = np.array([self._scores.get(e, math.nan) for e in touched], np.float32)
            rough[index] = known[np.searchsorted(touched, keys // 2)]
        self._forget()
        out = [
            Output(
                t,
                "/perception/terrain/scan",
                {
                    "xyz": ahead,
                    "roughness": rough,
                    "laser": stream,
                    "scores": scores,
                    "events": data,
                },
            )
        ]
        self._update_cap()
        if self._next_grid is None or t >= self._next_grid:
            self._next_grid = t + st.grid_period_s
            out.append(Output(t, "/perception/terrain/grid", self._grid()))
        return out

    def _add(self, patch: np.ndarray, pts: np.ndarray, laser: int) -> list[int]:
        """Put ``pts`` into their patches (kept in time order, the newest ``max_patch_points``);
        return the events that got points, in route order."""
        cap = self.settings.max_patch_points
        keys = np.unique(patch).tolist()
        for key in keys:
            chunk = pts[patch == key] if len(keys) > 1 else pts
            n_new = len(chunk)
            ids = np.full(n_new, laser, np.int16)
            if key in self._patches:
                old, old_ids = self._patches[key]
                chunk, ids = np.concatenate([old, chunk]), np.concatenate([old_ids, ids])
            if len(chunk) > 1:
                by_time = np.argsort(chunk[:, 3], kind="stable")[-cap:]
                chunk, ids = chunk[by_time], ids[by_time]
            self._patches[key] = (chunk, ids)
            self._growth.setdefault(key // 2, [0, 0])[1] += n_new
        return sorted({key // 2 for key in keys})

    def _rescore(self, events: list[int]):
        """Score those of ``events`` due (:meth:`_due`): ``(scores, dataset)``, the dataset of
        exactly what was scored (None when nothing was)."""
        ready = []
        for e in events:
            left, right = self._patches.get(2 * e), self._patches.get(2 * e + 1)
            if left is not None and right is not None and self._due(e, len(left[0]), len(right[0])):
                ready.append((e, left, right))
        if not ready:
            return np.zeros(0), None
        n = len(ready)
        patches = [p for _, left, right in ready for p in (left, right)]
        pose_t, pos, _ = self._pose
        data = TerrainDataset(
            points=np.concatenate([p[0] for p in patches]),
            offsets=np.r_[0, np.cumsum([len(p[0]) for p in patches])],
            laser=np.concatenate([p[1] for p in patches]),
            t=np.full(n, pose_t),
            shock=np.zeros(n),
            speed=np.full(n, self._speed),
            ruggedness=np.zeros(n),
            distance=self._event * np.array([e for e, _, _ in ready], np.float64),
            position=np.broadcast_to(pos[:2], (n, 2)),
            meta={"source": "run"},
        )
        threads = numba.get_num_threads()
        numba.set_num_threads(1)  # a few small patches: threads would cost more than they save
        try:
            scores = self._clf.decision_function(data)
        finally:
            numba.set_num_threads(threads)
        self._scores.update(zip([e for e, _, _ in ready], scores.tolist()))
        for e, left, right in ready:
            self._growth[e] = [len(left[0]) + len(right[0]), 0]
        if "proactive" not in self.skipped:
            over = scores >= self.operating.value
            predicted = np.where(over, np.interp(scores, *self._knots), 0.0).tolist()
            self._predicted.update(zip([e for e, _, _ in ready], predicted))
        # the grid: each cell under a scored event's points takes the event's latest score
        res = self.settings.grid_resolution_m
        cells = np.floor(data.points[:, :2] / res).astype(np.int64).tolist()
        values = np.repeat(scores, np.diff(data.offsets[::2])).tolist()
        self._cells.update(zip(map(tuple, cells), values))
        return scores, data

    def _due(self, e: int, n_left: int, n_right: int) -> bool:
        """Whether event ``e`` is to be scored now: each patch holds at least 2 points, and the
        points added since it was last scored are at least as many as it was scored on (so an event
        is scored a few times as its patches fill, and a point costs a bounded share of scoring
        however long its event stays in view)."""
        scored_on, added = self._growth[e]
        return min(n_left, n_right) >= 2 and added >= scored_on

    def _forget(self) -> None:
        """Drop the events the rear axle has left behind."""
        passed = math.floor(self._route / self._event)
        if passed <= self._passed:
            return
        self._passed = passed
        for e in [e for e in self._growth if e < passed]:
            del self._growth[e]
            self._scores.pop(e, None)
            self._predicted.pop(e, None)
        for key in [key for key in self._patches if key // 2 < passed]:
            del self._patches[key]

    def _update_cap(self) -> None:
        """The speed cap now: arrive at every event ahead scored above the threshold at the speed
        the planner would hold for the shock its score predicts, braking as the vehicle can; none
        once the rear axle has passed it."""
        if "proactive" in self.skipped:
            return
        alpha, floor, lim = (
            self._pair[0] * self.operating.gain,
            self._planner.floor,
            self.limit_now(),
        )
        cap = math.inf
        for e, r in self._predicted.items():
            if not r > 0:
                continue
            target = max(alpha / r, floor)
            if target >= lim:
                continue
            d = max(e * self._event - self._route - self._radius, 0.0)
            cap = min(cap, math.sqrt(target * target + 2.0 * self._decel * d))
        self._cap = cap

    def _grid(self) -> dict:
        st = self.settings
        res = st.grid_resolution_m
        n = int(round(st.grid_size_m / res))
        _, pos, _ = self._pose
        x0 = int(math.floor(pos[0] / res)) - n // 2
        y0 = int(math.floor(pos[1] / res)) - n // 2
        data = np.full((n, n), -1, np.int8)
        scale = 50.0 / self._mu if self._mu > 0 else 50.0
        for (cx, cy), v in list(self._cells.items()):
            i, j = cy - y0, cx - x0
            if 0 <= i < n and 0 <= j < n:
                data[i, j] = int(min(max(round(v * scale), 0), 100))
            elif abs(i - n // 2) > n or abs(j - n // 2) > n:
                del self._cells[(cx, cy)]
        return {
            "origin": (x0 * res, y0 * res),
            "resolution": res,
            "width": n,
            "height": n,
            "data": data.reshape(-1),
        }

    # -- diagnostics ------------------------------------------------------------------------------
    def _diagnostics(self, t: float) -> list[Output]:
        if self._next_diag is None:
            self._next_diag = t + self.settings.diagnostics_period_s
            return []
        if t < self._next_diag:
            return []
        self._next_diag = t + self.settings.diagnostics_period_s
        status = []
        for stream in sorted(self.counts):
            lat = np.asarray(self._window.get(stream, [0.0])) * 1e3
            status.append(
                {
                    "name": f"learn2drive run: {stream}",
                    "level": 1 if self.nan_skipped.get(stream) else 0,
                    "message": "messages with NaN values skipped"
                    if self.nan_skipped.get(stream)
                    else "ok",
                    "values": {
                        "messages": str(self.counts[stream]),
                        "skipped_nan": str(self.nan_skipped.get(stream, 0)),
                        "latency_p50_ms": f"{np.percentile(lat, 50):.3f}",
                        "latency_p99_ms": f"{np.percentile(lat, 99):.3f}",
                    },
                }
            )
        if any(s in self.roles.lasers for s in self.counts):
            status.append(
                {
                    "name": "learn2drive run: laser points",
                    "level": 0,
                    "message": "non-finite points dropped",
                    "values": {"dropped": str(self.nan_points)},
                }
            )
        if self._camera is not None:  # the camera part: perception/detect.py
            status.append(
                {
                    "name": "learn2drive run: camera frames",
                    "level": 0,
                    "message": "frames by how their windows were proposed",
                    "values": {k: str(v) for k, v in self._camera.counts.items()},
                }
            )
        for part, why in self.skipped.items():
            status.append(
                {"name": f"learn2drive run: {part}", "level": 1, "message": f"skipped: {why}"}
            )
        self._window = {}
        return [Output(t, "/diagnostics", {"status": status})]

    def summary(self) -> dict:
        """Counts and latency over everything stepped so far (latency in ms)."""
        lat = {
            s: {
                "messages": len(v),
                "p50_ms": float(np.percentile(np.asarray(v) * 1e3, 50)),
                "p99_ms": float(np.percentile(np.asarray(v) * 1e3, 99)),
            }
            for s, v in self.latency.items()
            if v
        }
        return {
            "skipped": dict(self.skipped),
            "messages": dict(self.counts),
            "skipped_nan": dict(self.nan_skipped),
            "nan_points_dropped": self.nan_points,
            "latency": lat,
        }
