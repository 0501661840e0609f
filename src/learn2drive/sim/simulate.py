"""Run the world: route -> driver -> vehicle -> sensors -> :class:`Drive` plus ground truth."""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

from learn2drive.errors import ParameterError
from learn2drive.io.drive import Drive, FrameStream, PointCloud, TimeSeries, Transform
from learn2drive.progress import Progress
from learn2drive.sim import driver as drv
from learn2drive.sim import kernels as kn
from learn2drive.sim import sensors as sn
from learn2drive.sim import terrain as tr
from learn2drive.sim import vehicle as vh

NOISE_CHUNK = 4096  # IMU noise is drawn in blocks of this many samples, whatever the driver
SCAN_CHUNK = 1500  # laser scans per kernel call (20 s at 75 Hz): the unit of progress


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated world except its length and seed."""

    route: tr.RouteConfig
    vehicle: vh.VehicleConfig = vh.VehicleConfig()
    imu: sn.ImuConfig = sn.ImuConfig()
    pose_error: sn.PoseErrorConfig = sn.PoseErrorConfig()
    driver: drv.DriverConfig = drv.DriverConfig()
    lasers: tuple[sn.LaserConfig, ...] = sn.laser_set(1)

    def validate(self) -> None:
        self.route.validate()
        self.vehicle.validate()
        self.imu.validate()
        self.pose_error.validate()
        self.driver.validate()
        for i, laser in enumerate(self.lasers):
            laser.validate(f"laser {i}")


#: Named worlds: one per route preset, with one roof laser.
PRESETS: dict[str, SimConfig] = {name: SimConfig(route=cfg) for name, cfg in tr.ROUTES.items()}


@dataclasses.dataclass
class Truth:
    """Ground truth beside the Drive, one row per 100 Hz sample (``t``), world frame ``odom``.

    ``body_accel_z`` is the true vertical acceleration of the body at the IMU (no gravity, no
    noise); ``shock`` is its suspension part alone (what the road does to the body).
    ``wheel_contact`` holds the rear left and right tyre contact points (N, 2, 3); ``wheel_labels``
    the roughness kind under each (codes into :data:`learn2drive.sim.terrain.KINDS`). ``height(x,
    y)`` is the true ground.
    """

    route: tr.Route
    t: np.ndarray
    position: np.ndarray
    rpy: np.ndarray
    velocity: np.ndarray
    speed: np.ndarray
    distance: np.ndarray
    body_accel_z: np.ndarray
    shock: np.ndarray
    specific_force: np.ndarray
    angular_rate: np.ndarray
    wheel_contact: np.ndarray
    wheel_station: np.ndarray
    wheel_labels: np.ndarray
    pose_error_position: np.ndarray
    pose_error_rpy: np.ndarray
    command: np.ndarray
    plan: np.ndarray | None

    def height(self, x, y) -> np.ndarray:
        return self.route.height(x, y)

    @property
    def stretches(self) -> list[dict[str, Any]]:
        return self.route.as_dict()["stretches"]


def _resolve(route, lasers) -> SimConfig:
    if isinstance(route, SimConfig):
        config = route
    elif isinstance(route, tr.RouteConfig):
        config = SimConfig(route=route)
    elif isinstance(route, str):
        if route not in PRESETS:
            raise ParameterError(f"unknown route {route!r}; presets: {', '.join(PRESETS)}")
        config = PRESETS[route]
    else:
        raise ParameterError(
            f"route must be a preset name, a RouteConfig or a SimConfig, got {type(route).__name__}"
        )
    if lasers is not None:
        if isinstance(lasers, bool) or not isinstance(lasers, (numbers.Integral, Sequence)):
            raise ParameterError(
                f"lasers must be a count or a sequence of LaserConfig, got {lasers!r}"
            )
        if isinstance(lasers, numbers.Integral):
            lasers = sn.laser_set(int(lasers))
        elif not all(isinstance(x, sn.LaserConfig) for x in lasers):
            raise ParameterError("lasers must be a count or a sequence of LaserConfig")
        config = dataclasses.replace(config, lasers=tuple(lasers))
    return config


def simulate(
    route: str | tr.RouteConfig | SimConfig = "mountain",
    miles: float = 10.0,
    seed: int = 1,
    *,
    driver: drv.DriverLike = "human",
    lasers: int | Sequence[sn.LaserConfig] | None = None,
    pose_error: sn.PoseErrorConfig | None = None,
    human: str | drv.DriverConfig | None = None,
    lasers_near_wheels: float | None = None,
    progress: Progress | None = None,
) -> Drive:
    """Drive ``miles`` of a route and return the :class:`Drive` with ground truth in
    ``meta["truth"]``.

    ``lasers``: a count (0 skips the laser, the fast choice for closed-loop speed planning) or
    explicit :class:`~learn2drive.sim.sensors.LaserConfig` s; default: the preset's one laser.
    ``human``: the human driver's model, a name in :data:`~learn2drive.sim.driver.HUMANS`
    (``"near-limit"``, the presets' default, or ``"calibrated"``) or a
    :class:`~learn2drive.sim.driver.DriverConfig`; default: the preset's.
    ``lasers_near_wheels``: keep only the laser returns that may lie within this many metres of a
    rear wheel's path by the pose estimate (:func:`wheel_corridor`; what the terrain labeller
    uses), skipping the rest before their costly part: those kept are the same bit for bit.
    ``progress(done, total, stage)`` is called as the run advances, in per cent of the whole run.
    Every parameter is checked before any work starts (:class:`ParameterError`).
    """
    config = _resolve(route, lasers)
    if pose_error is not None:
        config = dataclasses.replace(config, pose_error=pose_error)
    if human is not None:
        if isinstance(human, str) and human not in drv.HUMANS:
            raise ParameterError(f"unknown human {human!r}; choices: {', '.join(drv.HUMANS)}")
        if not isinstance(human, (str, drv.DriverConfig)):
            raise ParameterError(f"human must be a name or a DriverConfig, got {human!r}")
        config = dataclasses.replace(
            config, driver=drv.HUMANS[human] if isinstance(human, str) else human
        )
    config.validate()
    miles = tr.check_miles(miles)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    drv.check_driver(driver)
    if lasers_near_wheels is not None and not (
        isinstance(lasers_near_wheels, numbers.Real)
        and not isinstance(lasers_near_wheels, bool)
        and np.isfinite(lasers_near_wheels)
        and lasers_near_wheels > 0
    ):
        raise ParameterError(f"lasers_near_wheels must be > 0 m, got {lasers_near_wheels!r}")

    def report(fraction: float, stage: str) -> None:
        if progress is not None:
            progress(round(100 * fraction), 100, stage)

    laser_weight = 0.8 if config.lasers else 0.0

    world = tr.build_route(config.route, miles, int(seed))
    rng = lambda part: np.random.default_rng([int(seed), part])  # noqa: E731
    plan = None
    if driver == "human":
        plan = drv.human_plan(world, config.driver, rng(2))
    elif driver == "limit":
        plan = drv.limit_plan(world)
    report(0.0, "driving")
    rec = _drive(
        world,
        config,
        plan,
        driver if plan is None else None,
        rng(3),
        lambda f: report((1 - laser_weight) * f, "driving"),
    )
    rec[:, kn.R_LIMIT] = world.speed_limit_at(rec[:, kn.R_S])
    n = len(rec)
    pos_err, rpy_err = sn.pose_errors(config.pose_error, n, config.vehicle.dt, rng(4))
    true_pos, true_rpy, est_pos, est_rpy = estimated_pose(rec, pos_err, rpy_err)
    wheel_rng = rng(5)
    scale = 1.0 + config.pose_error.speed_scale * wheel_rng.standard_normal()
    wheel = np.maximum(
        rec[:, kn.R_V] * scale + config.pose_error.speed_noise * wheel_rng.standard_normal(n), 0.0
    )
    t = rec[:, kn.R_T].copy()
    src = f"learn2drive.sim:{config.route.name}"
    corridor = (
        wheel_corridor(est_pos, est_rpy, config.vehicle.track_m / 2, float(lasers_near_wheels))
        if lasers_near_wheels is not None and config.lasers
        else (np.empty(0, np.int64), 1.0)
    )
    lasers = []
    for i, (lname, laser) in enumerate(zip(laser_names(config), config.lasers)):

        def done(f, i=i, lname=lname):
            return report(1 - laser_weight + laser_weight * (i + f) / len(config.lasers), lname)

        lasers.append(
            _laser_stream(
                world,
                laser,
                t,
                true_pos,
                true_rpy,
                rec[:, kn.R_S],
                est_pos,
                est_rpy,
                rng(10 + i),
                f"{src}/{lname}",
                done,
                corridor,
                lasers_near_wheels,
            )
        )
    drive = assemble(
        world,
        config,
        miles,
        int(seed),
        rec,
        (pos_err, rpy_err),
        (est_pos, est_rpy),
        scale,
        wheel,
        lasers,
        plan,
    )
    report(1.0, "done")
    return drive


def laser_names(config: SimConfig) -> list[str]:
    """The lasers' stream names: ``laser`` for one laser, else ``laser_0``, ``laser_1``, ..."""
    n = len(config.lasers)
    return ["laser"] if n == 1 else [f"laser_{i}" for i in range(n)]


#: What :func:`wheel_corridor` adds to the distance asked for, m: the float32 laser points and the
#: labeller's interpolated yaw between pose samples move a point or a track by far less.
CORRIDOR_SLACK_M = 0.02


def wheel_corridor(
    est_pos, est_rpy, half_track: float, distance: float
) -> tuple[np.ndarray, float]:
    """(sorted cell keys, cell side) of :func:`~learn2drive.sim.kernels.corridor_keys` covering
    every point within ``distance`` of either rear wheel's path by the estimated pose (the rear
    axle's centre +- ``half_track`` across the heading, between pose samples as the labeller
    interpolates it). A point within ``distance`` of the path is within ``reach`` = ``distance``
    + half the largest step between a wheel's pose samples + :data:`CORRIDOR_SLACK_M` of a sample;
    with cells of 4 / 3 ``reach`` a beam's points tested every half cell
    (:func:`~learn2drive.sim.kernels.raycast`) find it."""
    yaw = est_rpy[:, 2]
    across = half_track * np.column_stack([-np.sin(yaw), np.cos(yaw)])
    wheels = np.concatenate([est_pos[:, :2] + across, est_pos[:, :2] - across])
    n = len(est_pos)
    gap = 0.0
    if n > 1:
        steps = np.hypot(*np.diff(wheels.reshape(2, n, 2), axis=1).reshape(-1, 2).T)
        gap = float(steps.max())
    cell = 4.0 / 3.0 * (distance + 0.5 * gap + CORRIDOR_SLACK_M)
    return kn.corridor_keys(np.ascontiguousarray(wheels), cell), cell


def estimated_pose(rec: np.ndarray, pos_err: np.ndarray, rpy_err: np.ndarray):
    """``(true position, true rpy, estimated position, estimated rpy)`` of the record's rows: the
    estimate is the truth plus the errors, yaw wrapped to [-pi, pi)."""
    true_pos = np.ascontiguousarray(rec[:, [kn.R_X, kn.R_Y, kn.R_Z]])
    true_rpy = np.ascontiguousarray(rec[:, [kn.R_ROLL, kn.R_PITCH, kn.R_YAW]])
    est_pos = true_pos + pos_err
    est_rpy = true_rpy + rpy_err
    est_rpy[:, 2] = (est_rpy[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return true_pos, true_rpy, est_pos, est_rpy


def assemble(
    world: tr.Route,
    config: SimConfig,
    miles: float,
    seed: int,
    rec: np.ndarray,
    errors: tuple[np.ndarray, np.ndarray],
    estimate: tuple[np.ndarray, np.ndarray],
    scale: float,
    wheel: np.ndarray,
    lasers: Sequence[FrameStream],
    plan,
) -> Drive:
    """The :class:`Drive` of a finished record (rows of ``kernels.R_*``, the speed limit filled
    in): its sensor streams, the laser streams ``lasers`` (one per ``config.lasers``), the
    transforms and the ground truth in ``meta``. ``errors`` and ``estimate`` are the pose errors and
    the estimated pose per row, ``scale`` the wheel-speed scale error, ``wheel`` the wheel speed."""
    pos_err, rpy_err = errors
    est_pos, est_rpy = estimate
    n = len(rec)
    true_pos = np.ascontiguousarray(rec[:, [kn.R_X, kn.R_Y, kn.R_Z]])
    true_rpy = np.ascontiguousarray(rec[:, [kn.R_ROLL, kn.R_PITCH, kn.R_YAW]])
    v_world = _world_velocity(rec)
    est_speed = rec[:, kn.R_V] * scale
    v_body = _to_body(v_world * scale, est_rpy)
    t = rec[:, kn.R_T].copy()
    name = f"sim-{config.route.name}-{miles:g}mi-seed{seed}"
    src = f"learn2drive.sim:{config.route.name}"
    drive = Drive(name)
    drive.add(
        "imu",
        TimeSeries(
            "imu",
            t,
            {
                "accel": rec[:, [kn.R_AX, kn.R_AY, kn.R_AZ]],
                "gyro": rec[:, [kn.R_GX, kn.R_GY, kn.R_GZ]],
            },
            source=f"{src}/imu",
            frame_id="base_link",
        ),
    )
    drive.add(
        "pose",
        TimeSeries(
            "odometry",
            t,
            {
                "position": est_pos,
                "rpy": est_rpy,
                "velocity": v_body,
                "speed": est_speed,
                "distance": rec[:, kn.R_S].copy(),
            },
            units={"distance": "m"},
            source=f"{src}/pose",
            frame_id="odom",
        ),
    )
    drive.add("wheel_speed", TimeSeries("speed", t, {"speed": wheel}, source=f"{src}/wheel_speed"))
    drive.add(
        "speed_limit",
        TimeSeries(
            "series",
            t,
            {"speed_limit": rec[:, kn.R_LIMIT].copy()},
            units={"speed_limit": "m/s"},
            source=f"{src}/speed_limit",
        ),
    )
    drive.transforms["imu"] = Transform("base_link", "imu", np.eye(4))
    for lname, laser, stream in zip(laser_names(config), config.lasers, lasers):
        drive.add(lname, stream)
        drive.transforms[lname] = Transform("base_link", lname, laser.mount_matrix())

    wheel_st = rec[:, [kn.R_SL, kn.R_SR]]
    wheel_d = rec[:, [kn.R_DL, kn.R_DR]]
    contact = np.empty((n, 2, 3))
    contact[..., :2] = world.to_xy(wheel_st, wheel_d)
    contact[..., 2] = world.elevation(wheel_st) + rec[:, [kn.R_UL, kn.R_UR]]
    drive.meta.update(
        {
            "source": "learn2drive.sim",
            "seed": int(seed),
            "config": config,
            "route": world.as_dict(),
            "truth": Truth(
                route=world,
                t=t,
                position=true_pos,
                rpy=true_rpy,
                velocity=v_world,
                speed=rec[:, kn.R_V].copy(),
                distance=rec[:, kn.R_S].copy(),
                body_accel_z=rec[:, kn.R_BODY_ACC].copy(),
                shock=rec[:, kn.R_HEAVE_ACC].copy(),
                specific_force=rec[:, [kn.R_FX, kn.R_FY, kn.R_FZ]],
                angular_rate=rec[:, [kn.R_WX, kn.R_WY, kn.R_WZ]],
                wheel_contact=contact,
                wheel_station=wheel_st,
                wheel_labels=world.labels(wheel_st, wheel_d),
                pose_error_position=pos_err,
                pose_error_rpy=rpy_err,
                command=rec[:, kn.R_CMD].copy(),
                plan=plan,
            ),
        }
    )
    return drive


def _drive(world: tr.Route, config: SimConfig, plan, driver_fn, rng, report) -> np.ndarray:
    """The vehicle kernel over the whole route; one row of ``kernels.R_*`` columns per sample."""
    vcfg = config.vehicle
    vp = vh.vehicle_params(vcfg, world.length)
    qm = vcfg.corner.discretize(vcfg.dt / vcfg.substeps)
    ip = config.imu.params()
    bias = np.r_[
        rng.standard_normal(3) * config.imu.accel_bias,
        rng.standard_normal(3) * config.imu.gyro_bias,
    ]
    state = vh.initial_state(world, vcfg, bias)
    arrays = world.arrays
    cl, tile, stretches, items, _, params = arrays
    mean_limit = float(np.mean(world.limit))
    capacity = int(world.length / (0.5 * mean_limit) / vcfg.dt) + NOISE_CHUNK
    rec = np.zeros((capacity, kn.N_REC))
    k, finished = 0, False
    noise = np.empty((0, kn.N_NOISE))
    noise_k0 = 0
    while not finished:
        if k >= noise_k0 + len(noise):
            noise_k0 += len(noise)
            noise = rng.standard_normal((NOISE_CHUNK, kn.N_NOISE))
        if k + 1 >= len(rec):
            rec = np.concatenate([rec, np.zeros_like(rec)])
        kmax = min(noise_k0 + len(noise), len(rec) - 1)
        if driver_fn is None:
            k, finished = kn.advance(
                rec,
                k,
                kmax,
                state,
                plan,
                drv.PLAN_DS,
                cl,
                tile,
                stretches,
                items,
                params,
                qm,
                vp,
                noise,
                noise_k0,
                ip,
            )
        else:
            while k < kmax:
                nz = noise[k - noise_k0]
                kn.record(rec, k, state, cl, params, vp, nz, ip)
                if state[kn.S_S] >= world.length:
                    k, finished = k + 1, True
                    break
                accel_z = rec[: k + 1, kn.R_AZ]
                accel_z.flags.writeable = (
                    False  # a view of the record: the driver must not change it
                )
                here = drv.DriverState(
                    t=rec[k, kn.R_T],
                    distance=state[kn.S_S],
                    speed=state[kn.S_V],
                    speed_limit=float(world.speed_limit_at(state[kn.S_S])),
                    accel_z=accel_z,
                )
                cmd = driver_fn(here)
                try:
                    cmd = float(cmd)
                except (TypeError, ValueError):
                    raise ParameterError(
                        f"driver returned {cmd!r} at sample {k} (t={here.t:.2f} s); "
                        "it must return a speed in m/s"
                    ) from None
                if not np.isfinite(cmd):
                    raise ParameterError(
                        f"driver returned a non-finite speed {cmd} at sample {k} (t={here.t:.2f} s)"
                    )
                rec[k, kn.R_CMD] = kn.step(
                    state, cmd, cl, tile, stretches, items, params, qm, vp, nz, ip
                )
                k += 1
        report(min(state[kn.S_S] / world.length, 1.0))
    return rec[:k]


def _world_velocity(rec: np.ndarray) -> np.ndarray:
    yaw = rec[:, kn.R_YAW]
    v = rec[:, kn.R_V]
    return np.column_stack([v * np.cos(yaw), v * np.sin(yaw), rec[:, kn.R_VZ]])


def _to_body(v_world: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """World vectors into the body frame of each (roll, pitch, yaw): R(rpy)^T v (ZYX)."""
    r, p, y = rpy.T
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    vx, vy, vz = v_world.T
    hx = cy * vx + sy * vy  # undo yaw
    hy = -sy * vx + cy * vy
    bx = cp * hx - sp * vz  # undo pitch
    bz0 = sp * hx + cp * vz
    by = cr * hy + sr * bz0  # undo roll
    bz = -sr * hy + cr * bz0
    return np.column_stack([bx, by, bz])


class _Scans:
    """Loader of one scan from the concatenated point arrays (views, no copies)."""

    def __init__(self, offsets, xyz, t, beam, rng_):
        self.offsets, self.xyz, self.t, self.beam, self.range = offsets, xyz, t, beam, rng_

    def __call__(self, i: int) -> PointCloud:
        a, b = self.offsets[i], self.offsets[i + 1]
        return PointCloud(
            self.xyz[a:b], self.t[a:b], {"beam": self.beam[a:b], "range": self.range[a:b]}
        )


def _laser_stream(
    world,
    laser: sn.LaserConfig,
    t,
    true_pos,
    true_rpy,
    station,
    est_pos,
    est_rpy,
    rng,
    source,
    report,
    corridor,
    near_wheels,
) -> FrameStream:
    period = 1.0 / laser.rate_hz
    beam_dt = laser.sweep_fraction * period / max(laser.beams - 1, 1)
    sweep = beam_dt * (laser.beams - 1)
    scan_t = np.arange(0.0, t[-1] - sweep + 1e-9, period)
    nb = laser.beams
    total = len(scan_t) * nb
    xyz = np.empty((total, 3), dtype=np.float32)
    pt = np.empty(total)
    beam = np.empty(total, dtype=np.int16)
    rng_ = np.empty(total, dtype=np.float32)
    counts = np.zeros(len(scan_t), dtype=np.int64)
    dirs = laser.directions()
    mount = laser.mount_matrix()
    cl, tile, stretches, items, bound, params = world.arrays
    station = np.ascontiguousarray(station)
    w = 0
    for c0 in range(0, len(scan_t), SCAN_CHUNK):
        c1 = min(c0 + SCAN_CHUNK, len(scan_t))
        noise = rng.standard_normal((c1 - c0, nb), dtype=np.float32)
        w += kn.cast_scans(
            scan_t[c0:c1],
            dirs,
            mount,
            beam_dt,
            laser.max_range_m,
            laser.range_noise_m,
            noise,
            t[0],
            t[1] - t[0],
            true_pos,
            true_rpy,
            station,
            est_pos,
            est_rpy,
            cl,
            tile,
            stretches,
            items,
            bound,
            params,
            xyz[w:],
            pt[w:],
            beam[w:],
            rng_[w:],
            counts[c0:c1],
            *corridor,
        )
        report(c1 / len(scan_t))
    offsets = np.r_[0, np.cumsum(counts)]
    meta = {
        "msgtype": "sensor_msgs/msg/PointCloud2",
        "tilt_deg": laser.tilt_deg,
        "beams": nb,
        "resolution_deg": laser.resolution_deg,
        "rate_hz": laser.rate_hz,
        "max_range_m": laser.max_range_m,
        "points": int(w),
    }
    if near_wheels is not None:
        meta["near_wheels_m"] = float(near_wheels)
    return FrameStream(
        kind="points",
        t=scan_t,
        loader=_Scans(offsets, xyz[:w], pt[:w], beam[:w], rng_[:w]),
        source=source,
        frame_id="odom",
        meta=meta,
    )
