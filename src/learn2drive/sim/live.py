"""The simulated world stepped by its caller: sensors out every 10 ms, a speed command in.

:class:`LiveSim` is :func:`~learn2drive.sim.simulate` turned inside out for a closed-loop driver
that needs more than :class:`~learn2drive.sim.DriverState` (the pose, the laser scans): each
:meth:`~LiveSim.sense` records the next 100 Hz sample and returns the messages that became known
with it, each :meth:`~LiveSim.advance` moves the car one period under a commanded speed (the speed
controller changes it by at most +0.02 / -0.09 mph per step, as :class:`learn2drive.speed.Vehicle`
assumes), and :meth:`~LiveSim.drive` is the finished :class:`~learn2drive.io.Drive`, built by the
same code as ``simulate``'s.

The same kernels and random streams as ``simulate`` are used (vehicle, IMU noise, wheel speed, laser
range noise), so a caller that commands what a ``simulate`` driver callable would gets the same
drive, byte for byte, with one exception: ``simulate`` draws the pose estimate's errors for the
whole drive at once (their draws depend on its length), which a causal world cannot; here they are
the same Ornstein-Uhlenbeck processes drawn sample by sample. With
:meth:`~learn2drive.sim.PoseErrorConfig.none` the two agree on every stream.

Lasers are ray cast in the loop, at the true pose of each beam's time, not precomputed: a scan
depends on the body's pitch and roll, which depend on the speed driven. A scan is delivered with the
first sample after its last beam (its sweep lasts 3.3 ms of the 13.3 ms period), before that
sample's other messages, stamped with its first beam's time as ``simulate`` stamps it.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import numbers
from collections.abc import Sequence

import numpy as np

from learn2drive.errors import ParameterError
from learn2drive.io.drive import Drive, FrameStream, PointCloud, TimeSeries
from learn2drive.sim import kernels as kn
from learn2drive.sim import sensors as sn
from learn2drive.sim import terrain as tr
from learn2drive.sim import vehicle as vh
from learn2drive.sim.simulate import (
    NOISE_CHUNK,
    SimConfig,
    _resolve,
    _Scans,
    assemble,
    estimated_pose,
    laser_names,
)

#: Samples of pose-error and wheel-speed noise drawn at a time (the draws do not depend on it).
BLOCK = 4096


class _PoseErrors:
    """The pose estimate's six errors (x, y, z, roll, pitch, yaw), each an Ornstein-Uhlenbeck
    process of :func:`learn2drive.sim.sensors.random_walk`'s statistics, drawn causally."""

    def __init__(self, config: sn.PoseErrorConfig, dt: float, rng):
        att, yaw = np.radians(config.attitude_deg), np.radians(config.yaw_deg)
        std = np.array(
            [config.horizontal_m, config.horizontal_m, config.vertical_m, att, att, yaw],
        )
        tau = np.array(
            [
                config.horizontal_tau_s,
                config.horizontal_tau_s,
                config.vertical_tau_s,
                config.attitude_tau_s,
                config.attitude_tau_s,
                config.yaw_tau_s,
            ]
        )
        self.phi = np.exp(-dt / tau)
        self.sigma = std * np.sqrt(1 - self.phi * self.phi)
        self.rng = rng
        self.x = rng.standard_normal(6) * std
        self.first = True
        self.block = np.empty((0, 6))
        self.i = 0

    def next(self) -> np.ndarray:
        if self.first:
            self.first = False
            return self.x.copy()
        if self.i >= len(self.block):
            self.block, self.i = self.rng.standard_normal((BLOCK, 6)), 0
        self.x = self.phi * self.x + self.sigma * self.block[self.i]
        self.i += 1
        return self.x.copy()


class _Normals:
    """Standard normal draws one at a time, in the order ``rng.standard_normal(n)`` gives them."""

    def __init__(self, rng):
        self.rng, self.block, self.i = rng, np.empty(0), 0

    def next(self) -> float:
        if self.i >= len(self.block):
            self.block, self.i = self.rng.standard_normal(BLOCK), 0
        self.i += 1
        return float(self.block[self.i - 1])


_EVERY_BEAM = np.empty(0, np.int64)  # no wheel corridor: every return is kept


class _Laser:
    """One laser's scans, cast as the car passes; the points kept for the finished drive."""

    def __init__(self, name: str, config: sn.LaserConfig, rng):
        self.name, self.config, self.rng = name, config, rng
        self.period = 1.0 / config.rate_hz
        self.beam_dt = config.sweep_fraction * self.period / max(config.beams - 1, 1)
        self.sweep = self.beam_dt * (config.beams - 1)
        self.dirs = config.directions()
        mount = config.mount_matrix()
        rm, self.tm = mount[:3, :3], mount[:3, 3].copy()
        # the beam directions in base_link, summed in cast_scans' order
        self.lb = np.column_stack(
            [
                rm[c, 0] * self.dirs[:, 0] + rm[c, 1] * self.dirs[:, 1] + rm[c, 2] * self.dirs[:, 2]
                for c in range(3)
            ]
        )
        self.next = 0  # the next scan to cast
        self.times: list[float] = []
        self.clouds: list[tuple[np.ndarray, ...]] = []

    def cast(self, j: int, t0: float, dt: float, w: LiveSim, n: int) -> PointCloud:
        """Scan ``j`` from the first ``n`` samples of the world ``w``: the beams of
        :func:`~learn2drive.sim.kernels.cast_scans` (its per-scan kernel, called here without its
        thread pool, whose start costs more than one scan), so the same points bit for bit."""
        nb = self.config.beams
        st = np.array([self.times_at(j)])
        noise = self.rng.standard_normal((1, nb), dtype=np.float32)
        xyz = np.empty((nb, 3))
        pt = np.empty(nb)
        beam = np.empty(nb, dtype=np.int16)
        rng_ = np.empty(nb)
        cl, tile, stretches, items, bound, params = w.world.arrays
        m = kn._cast_scan(
            0,
            st,
            self.lb,
            self.tm,
            self.beam_dt,
            self.sweep,
            self.config.max_range_m,
            self.config.range_noise_m,
            noise,
            t0,
            dt,
            w._true_pos[:n],
            w._true_rpy[:n],
            w._station[:n],
            w._est_pos[:n],
            w._est_rpy[:n],
            cl,
            tile,
            stretches,
            items,
            bound,
            params,
            xyz,
            pt,
            beam,
            rng_,
            0,
            _EVERY_BEAM,
            1.0,
        )
        cloud = (
            xyz[:m].astype(np.float32),
            pt[:m],
            beam[:m],
            rng_[:m].astype(np.float32),
        )
        self.times.append(float(st[0]))
        self.clouds.append(cloud)
        return PointCloud(cloud[0], cloud[1], {"beam": cloud[2], "range": cloud[3]})

    def times_at(self, j: int) -> float:
        """Scan ``j``'s first beam time, as ``np.arange(0, end, period)`` computes it."""
        return 0.0 + j * self.period

    def count(self, t_end: float) -> int:
        """How many scans a drive ending at ``t_end`` has (those ``simulate`` casts)."""
        return len(np.arange(0.0, t_end - self.sweep + 1e-9, self.period))

    def stream(self, source: str, t_end: float) -> FrameStream:
        """The scans of a drive ending at ``t_end`` (those ``simulate`` casts) as a FrameStream."""
        keep = self.count(t_end)
        clouds = self.clouds[:keep]
        counts = np.array([len(c[0]) for c in clouds], dtype=np.int64)
        join = lambda k, dtype, shape: (  # noqa: E731
            np.concatenate([c[k] for c in clouds]) if clouds else np.empty(shape, dtype)
        )
        loader = _Scans(
            np.r_[0, np.cumsum(counts)],
            join(0, np.float32, (0, 3)),
            join(1, np.float64, (0,)),
            join(2, np.int16, (0,)),
            join(3, np.float32, (0,)),
        )
        cfg = self.config
        meta = {
            "msgtype": "sensor_msgs/msg/PointCloud2",
            "tilt_deg": cfg.tilt_deg,
            "beams": cfg.beams,
            "resolution_deg": cfg.resolution_deg,
            "rate_hz": cfg.rate_hz,
            "max_range_m": cfg.max_range_m,
            "points": int(counts.sum()),
        }
        return FrameStream(
            kind="points",
            t=np.asarray(self.times[:keep], dtype=np.float64),
            loader=loader,
            source=source,
            frame_id="odom",
            meta=meta,
        )


class LiveSim:
    """A simulated drive of ``miles`` of ``route`` (a preset name, :class:`RouteConfig` or
    :class:`SimConfig`), stepped by its caller: ``while not world.finished: for t, stream, msg in
    world.sense(): ...; world.advance(command)``. ``lasers`` and ``pose_error`` as for
    :func:`~learn2drive.sim.simulate`."""

    def __init__(
        self,
        route: str | tr.RouteConfig | SimConfig = "mountain",
        miles: float = 10.0,
        seed: int = 1,
        *,
        lasers: int | Sequence[sn.LaserConfig] | None = None,
        pose_error: sn.PoseErrorConfig | None = None,
    ):
        config = _resolve(route, lasers)
        if pose_error is not None:
            config = dataclasses.replace(config, pose_error=pose_error)
        config.validate()
        self.miles = tr.check_miles(miles)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
        self.seed = int(seed)
        self.config = config
        self.world = tr.build_route(config.route, self.miles, self.seed)
        rng = lambda part: np.random.default_rng([self.seed, part])  # noqa: E731
        vcfg = config.vehicle
        self._vp = vh.vehicle_params(vcfg, self.world.length)
        self._qm = vcfg.corner.discretize(vcfg.dt / vcfg.substeps)
        self._ip = config.imu.params()
        self._noise_rng = rng(3)
        bias = np.r_[
            self._noise_rng.standard_normal(3) * config.imu.accel_bias,
            self._noise_rng.standard_normal(3) * config.imu.gyro_bias,
        ]
        self._state = vh.initial_state(self.world, vcfg, bias)
        self._noise = np.empty((0, kn.N_NOISE))
        self._noise_k0 = 0
        cap = int(self.world.length / (0.5 * float(np.mean(self.world.limit))) / vcfg.dt)
        cap += NOISE_CHUNK
        self._rec = np.zeros((cap, kn.N_REC))
        self._true_pos = np.zeros((cap, 3))
        self._true_rpy = np.zeros((cap, 3))
        self._est_pos = np.zeros((cap, 3))
        self._est_rpy = np.zeros((cap, 3))
        self._station = np.zeros(cap)
        self._errors = np.zeros((cap, 6))
        self._pose_errors = _PoseErrors(config.pose_error, vcfg.dt, rng(4))
        wheel_rng = rng(5)
        self._scale = 1.0 + config.pose_error.speed_scale * wheel_rng.standard_normal()
        self._wheel_noise = _Normals(wheel_rng)
        self._wheel = np.zeros(cap)
        self.lasers = [
            _Laser(name, laser, rng(10 + i))
            for i, (name, laser) in enumerate(zip(laser_names(config), config.lasers))
        ]
        self._limit_start = [float(x) for x in self.world.limit_start]
        self._limits = [float(x) for x in self.world.limit]
        self.k = 0  # samples recorded
        self.finished = False
        self._sensed = False

    # -- the streams ------------------------------------------------------------------------------
    def skeleton(self) -> Drive:
        """A drive with this world's streams and no data, for binding a consumer to the streams."""
        t = np.zeros(0)
        e3 = np.zeros((0, 3))
        drive = Drive(f"live-{self.config.route.name}-{self.miles:g}mi-seed{self.seed}")
        drive.add("imu", TimeSeries("imu", t, {"accel": e3, "gyro": e3}))
        drive.add(
            "pose",
            TimeSeries(
                "odometry",
                t,
                {"position": e3, "rpy": e3, "speed": t, "distance": t},
                frame_id="odom",
            ),
        )
        drive.add("wheel_speed", TimeSeries("speed", t, {"speed": t}))
        drive.add("speed_limit", TimeSeries("series", t, {"speed_limit": t}))
        for laser in self.lasers:
            drive.add(laser.name, FrameStream("points", t, lambda i: None, frame_id="odom"))
        return drive

    @property
    def t(self) -> float:
        """Time of the newest sample (s)."""
        return float(self._rec[self.k - 1, kn.R_T]) if self.k else 0.0

    @property
    def distance(self) -> float:
        return float(self._state[kn.S_S])

    @property
    def speed(self) -> float:
        """The car's true speed now (m/s)."""
        return float(self._state[kn.S_V])

    def _limit_at(self, s: float) -> float:
        """:meth:`Route.speed_limit_at` of one station, without numpy's per-call cost."""
        s = min(max(s, 0.0), self.world.length)
        i = min(max(bisect.bisect_right(self._limit_start, s) - 1, 0), len(self._limits) - 1)
        return self._limits[i]

    # -- one step ---------------------------------------------------------------------------------
    def _grow(self) -> None:
        n = len(self._rec)
        for name in ("_rec", "_true_pos", "_true_rpy", "_est_pos", "_est_rpy", "_errors"):
            a = getattr(self, name)
            setattr(self, name, np.concatenate([a, np.zeros_like(a)]))
        self._station = np.r_[self._station, np.zeros(n)]
        self._wheel = np.r_[self._wheel, np.zeros(n)]

    def sense(self) -> list[tuple[float, str, object]]:
        """Record the next sample; return ``(t, stream, message)`` of what it made known: laser
        scans completed before it, then the wheel speed, the speed limit, the pose and the IMU
        (a dict of field values each). The last sample of the route sets :attr:`finished`."""
        if self.finished or self._sensed:
            raise ParameterError("sense() again before advance(), or after the drive finished")
        k = self.k
        if k >= self._noise_k0 + len(self._noise):
            self._noise_k0 += len(self._noise)
            self._noise = self._noise_rng.standard_normal((NOISE_CHUNK, kn.N_NOISE))
        if k + 1 >= len(self._rec):
            self._grow()
        rec, state = self._rec, self._state
        cl, _, _, _, _, params = self.world.arrays
        kn.record(rec, k, state, cl, params, self._vp, self._noise[k - self._noise_k0], self._ip)
        rec[k, kn.R_LIMIT] = self._limit_at(rec[k, kn.R_S])
        err = self._pose_errors.next()
        self._errors[k] = err
        row = rec[k : k + 1]
        true_pos, true_rpy, est_pos, est_rpy = estimated_pose(row, err[None, :3], err[None, 3:])
        self._true_pos[k], self._true_rpy[k] = true_pos[0], true_rpy[0]
        self._est_pos[k], self._est_rpy[k] = est_pos[0], est_rpy[0]
        self._station[k] = rec[k, kn.R_S]
        v = rec[k, kn.R_V]
        sn_ = self.config.pose_error.speed_noise
        self._wheel[k] = max(v * self._scale + sn_ * self._wheel_noise.next(), 0.0)
        self.k = k + 1
        out = self._scans() if k >= 1 else []
        t = float(rec[k, kn.R_T])
        out += [
            (t, "wheel_speed", {"speed": self._wheel[k]}),
            (t, "speed_limit", {"speed_limit": rec[k, kn.R_LIMIT]}),
            (
                t,
                "pose",
                {
                    "position": est_pos[0],
                    "rpy": est_rpy[0],
                    "speed": v * self._scale,
                    "distance": rec[k, kn.R_S],
                },
            ),
            (
                t,
                "imu",
                {
                    "accel": rec[k, [kn.R_AX, kn.R_AY, kn.R_AZ]],
                    "gyro": rec[k, [kn.R_GX, kn.R_GY, kn.R_GZ]],
                },
            ),
        ]
        if state[kn.S_S] >= self.world.length:
            self.finished = True
        self._sensed = True
        return out

    def _scans(self, final: bool = False) -> list[tuple[float, str, object]]:
        """Scans whose last beam's pose is known: its interpolation needs the sample after."""
        n = self.k
        t0 = float(self._rec[0, kn.R_T])
        dt = float(self._rec[1, kn.R_T] - self._rec[0, kn.R_T])
        t_last = float(self._rec[n - 1, kn.R_T])
        out = []
        for laser in self.lasers:
            last = laser.count(t_last) if final else math.inf
            while laser.next < last:
                ts = laser.times_at(laser.next)
                if not final and math.floor((ts + laser.sweep - t0) / dt) + 1 > n - 1:
                    break
                cloud = laser.cast(laser.next, t0, dt, self, n)
                laser.next += 1
                out.append((ts, laser.name, cloud))
        out.sort(key=lambda m: m[0])
        return out

    def advance(self, command: float) -> float:
        """Drive one period at the commanded speed (m/s); returns the command as the speed
        controller used it (at least its minimum speed)."""
        if not self._sensed:
            raise ParameterError("advance() before sense()")
        try:
            command = float(command)
        except (TypeError, ValueError):
            raise ParameterError(
                f"command {command!r} at t={self.t:.2f} s is not a speed"
            ) from None
        if not math.isfinite(command):
            raise ParameterError(f"command {command} at t={self.t:.2f} s is not finite")
        if self.finished:
            raise ParameterError("the drive has finished")
        k = self.k - 1
        cl, tile, stretches, items, _, params = self.world.arrays
        nz = self._noise[k - self._noise_k0]
        used = kn.step(
            self._state,
            command,
            cl,
            tile,
            stretches,
            items,
            params,
            self._qm,
            self._vp,
            nz,
            self._ip,
        )
        self._rec[k, kn.R_CMD] = used
        self._sensed = False
        return float(used)

    # -- the result -------------------------------------------------------------------------------
    def drive(self) -> Drive:
        """The finished drive, as :func:`~learn2drive.sim.simulate` builds it (``meta["truth"]``
        included; ``truth.plan`` is None: the plan was the caller's)."""
        if not self.finished:
            raise ParameterError("the drive has not finished: sense() and advance() until it has")
        if self.k >= 2:
            self._scans(final=True)
        n = self.k
        rec = self._rec[:n]
        t_end = float(rec[-1, kn.R_T])
        src = f"learn2drive.sim:{self.config.route.name}"
        lasers = [laser.stream(f"{src}/{laser.name}", t_end) for laser in self.lasers]
        errors = self._errors[:n]
        return assemble(
            self.world,
            self.config,
            self.miles,
            self.seed,
            rec,
            (np.ascontiguousarray(errors[:, :3]), np.ascontiguousarray(errors[:, 3:])),
            (self._est_pos[:n].copy(), self._est_rpy[:n].copy()),
            self._scale,
            self._wheel[:n].copy(),
            lasers,
            None,
        )
