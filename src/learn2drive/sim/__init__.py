"""The embedded default world: a physically grounded driving simulator.

``simulate(route="mountain", miles=10.0, seed=1, *, driver="human", lasers=None, pose_error=None,
human=None, progress=None) -> Drive`` drives a named route (:data:`PRESETS`: ``easy``, ``mountain``,
``rough``, ``desert`` (the terrain part's), ``flat``; or a :class:`RouteConfig` /
:class:`SimConfig`)
and returns a Drive with these streams, all on one clock starting at t = 0:

* ``imu`` -- TimeSeries kind ``imu``, 100 Hz: ``accel`` (N, 3) m/s^2, body frame x forward, y left,
  z up, specific force (+9.81 on z at rest), with driveline vibration above 12 Hz, white noise and a
  walking bias; ``gyro`` (N, 3) rad/s.
* ``pose`` -- TimeSeries kind ``odometry``, 100 Hz, the ESTIMATED pose of base_link (above the rear
  axle, on the ground at rest) in frame ``odom``: ``position`` (N, 3) m, ``rpy`` (N, 3) rad,
  ``velocity`` (N, 3) body m/s, ``speed`` (N,) m/s, and ``distance`` (N,) m, the true station along
  the route's centre line (arc length).
* ``wheel_speed`` -- TimeSeries kind ``speed``, 100 Hz, field ``speed`` m/s.
* ``speed_limit`` -- TimeSeries kind ``series``, 100 Hz, field ``speed_limit`` (N,) m/s at the
  vehicle's position (with ``pose["distance"]`` it gives a station -> limit map, also after MCAP).
* ``laser`` (one laser) or ``laser_0``, ``laser_1``, ... -- FrameStream kind ``points``, 75 Hz, one
  :class:`~learn2drive.io.drive.PointCloud` per scan: ``xyz`` float32 (M, 3) in ``odom`` projected
  with the estimated pose (so it carries the false surfaces of pose error), per-point ``t`` float64,
  fields ``beam`` (int16 index 0..180) and ``range`` (float32 m). Beams without a return are left
  out.

``drive.transforms`` holds base_link -> ``imu`` and -> each laser. ``drive.meta["truth"]`` is a
:class:`Truth` (true poses, true body z acceleration and shock, true wheel contact points of the
rear wheels per sample, roughness labels under them, the pose errors, and ``height(x, y)`` of the
true ground via ``truth.route``); ``drive.meta["route"]`` is a dict: length, difficulty, speed-limit
segments, rough stretches (where, what kind).

Closed loop: ``driver`` is ``"human"`` (a model that sees rough road ahead and slows before it;
``human`` picks the model: ``"near-limit"``, every preset's, or ``"calibrated"``, the thesis's
desert driver, docs/human_driver.md),
``"limit"`` (speed limits alone) or a callable ``f(DriverState) -> speed (m/s)`` called every 10 ms
with time, distance, speed, speed limit and the raw IMU z acceleration so far; the vehicle's speed
controller limits changes to +0.02 / -0.09 mph per step. ``lasers=0`` skips the laser for fast
planner sweeps. The vehicle, IMU and laser ray casting run in numba kernels
(:mod:`learn2drive.sim.kernels`).

:class:`LiveSim` is the same world stepped by its caller (sensor messages out every 10 ms, laser
scans included; a speed command in): what ``learn2drive sim --driver BUNDLE`` closes the loop with.

The CLI is ``learn2drive sim --route mountain --miles 10 --seed 1 -o drive.mcap``.
"""

from learn2drive import _lazy

#: Where each public name lives; imported on first use (:mod:`learn2drive._lazy`), so that building
#: the ``learn2drive`` parser (which imports ``learn2drive.sim.cli``) does not import numba.
_HOMES = {
    **dict.fromkeys(("DriverConfig", "DriverState"), "driver"),
    **dict.fromkeys(("ImuConfig", "LaserConfig", "PoseErrorConfig", "laser_set"), "sensors"),
    **dict.fromkeys(("PRESETS", "SimConfig", "Truth", "simulate"), "simulate"),
    **dict.fromkeys(("KINDS", "ROUTES", "Route", "RouteConfig", "build_route"), "terrain"),
    **dict.fromkeys(("QuarterCar", "VehicleConfig"), "vehicle"),
    "LiveSim": "live",
}

__all__ = [
    "DriverConfig",
    "DriverState",
    "ImuConfig",
    "LaserConfig",
    "PoseErrorConfig",
    "laser_set",
    "PRESETS",
    "SimConfig",
    "Truth",
    "simulate",
    "KINDS",
    "ROUTES",
    "Route",
    "RouteConfig",
    "build_route",
    "QuarterCar",
    "VehicleConfig",
    "LiveSim",
]

#: The simulator's stage sharded through Dask, imported on first use.
_SUBMODULES = ("jobs",)

_lazy.package(__name__, _HOMES, _SUBMODULES)
