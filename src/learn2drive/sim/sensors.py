"""Sensor models on the simulator's one clock: IMU, pose estimate, wheel speed and roof lasers.

* IMU (100 Hz): specific force in the body frame (gravity projected through pitch and roll), a
  driveline vibration above 12 Hz whose frequency and amplitude grow with speed, white noise and a
  bias that walks; gyro likewise. Sampled inside the vehicle kernel (it must be known step by step to
  a closed-loop driver).
* Pose estimate (100 Hz): the true pose plus errors; roll, pitch, yaw and position errors are random
  walks held by a weak pull to zero (Ornstein-Uhlenbeck), so the relative error of two scans grows
  with the time between them (thesis fig. 3.3).
* Lasers: single-plane scanners on the roof (SICK LMS as on Stanley: 181 beams over 90 degrees at
  0.5 degree, 75 Hz, tilted down), ray cast against the height field at the true pose and projected
  into the world with the *estimated* pose, so the cloud carries the false surfaces of thesis 3.4.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit
from scipy.signal import lfilter

from learn2drive.errors import ParameterError
from learn2drive.io.drive import G
from learn2drive.sim import terrain as tr


@dataclasses.dataclass(frozen=True)
class ImuConfig:
    accel_noise: float = 0.05  # white noise per sample, m/s^2
    gyro_noise: float = 0.002  # rad/s
    accel_bias: float = 0.05  # initial bias std, m/s^2
    gyro_bias: float = 0.001  # rad/s
    accel_bias_walk: float = 0.002  # m/s^2 / sqrt(s)
    gyro_bias_walk: float = 0.0001  # rad/s / sqrt(s)
    vibration: float = 0.15  # driveline vibration amplitude at rest, m/s^2 ...
    vibration_per_mps: float = 0.02  # ... growing with speed
    vibration_hz: float = 15.0  # driveline frequency at rest (above the 12 Hz band edge) ...
    vibration_hz_per_mps: float = 1.2  # ... rising with speed ...
    vibration_max_hz: float = 45.0  # ... up to this (below Nyquist at 100 Hz)

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v) or v < 0:
                raise ParameterError(f"imu: {f.name} must be finite and >= 0, got {v}")
        if self.vibration_hz <= 12.0 or self.vibration_max_hz >= 50.0 or self.vibration_max_hz < self.vibration_hz:
            raise ParameterError("imu: driveline vibration must lie above 12 Hz and below the 50 Hz Nyquist "
                                 f"frequency, got {self.vibration_hz}..{self.vibration_max_hz} Hz")

    def params(self) -> np.ndarray:
        return np.array([self.accel_noise, self.gyro_noise, self.accel_bias_walk, self.gyro_bias_walk,
                         self.vibration, self.vibration_per_mps, self.vibration_hz, self.vibration_hz_per_mps,
                         self.vibration_max_hz, G])


@dataclasses.dataclass(frozen=True)
class PoseErrorConfig:
    """Stationary std and correlation time of each error of the pose estimate."""

    attitude_deg: float = 0.3  # roll and pitch
    attitude_tau_s: float = 30.0
    yaw_deg: float = 0.5
    yaw_tau_s: float = 60.0
    horizontal_m: float = 0.10
    horizontal_tau_s: float = 10.0
    vertical_m: float = 0.15
    vertical_tau_s: float = 30.0
    speed_scale: float = 0.005  # wheel-speed scale error std (tyre radius)
    speed_noise: float = 0.02  # wheel speed white noise, m/s

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v) or v < 0 or (f.name.endswith("tau_s") and v <= 0):
                raise ParameterError(f"pose error: {f.name} must be finite and {'> 0' if f.name.endswith('tau_s') else '>= 0'}, got {v}")

    @classmethod
    def none(cls) -> PoseErrorConfig:
        """A perfect pose estimate (for tests of the laser geometry)."""
        return cls(attitude_deg=0.0, yaw_deg=0.0, horizontal_m=0.0, vertical_m=0.0, speed_scale=0.0, speed_noise=0.0)


def random_walk(rng, n: int, dt: float, std: float, tau: float) -> np.ndarray:
    """An Ornstein-Uhlenbeck error of stationary ``std``: a random walk (increments std*sqrt(2 dt/tau))
    pulled back with time constant ``tau``; starts from its stationary distribution."""
    if std == 0 or n == 0:
        return np.zeros(n)
    phi = np.exp(-dt / tau)
    e = rng.standard_normal(n) * std * np.sqrt(1 - phi * phi)
    e[0] = rng.standard_normal() * std
    return lfilter([1.0], [1.0, -phi], e)


def pose_errors(config: PoseErrorConfig, n: int, dt: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """Position error (n, 3) m and roll / pitch / yaw error (n, 3) rad."""
    att = np.radians(config.attitude_deg)
    rpy = np.column_stack([random_walk(rng, n, dt, att, config.attitude_tau_s),
                           random_walk(rng, n, dt, att, config.attitude_tau_s),
                           random_walk(rng, n, dt, np.radians(config.yaw_deg), config.yaw_tau_s)])
    pos = np.column_stack([random_walk(rng, n, dt, config.horizontal_m, config.horizontal_tau_s),
                           random_walk(rng, n, dt, config.horizontal_m, config.horizontal_tau_s),
                           random_walk(rng, n, dt, config.vertical_m, config.vertical_tau_s)])
    return pos, rpy


@dataclasses.dataclass(frozen=True)
class LaserConfig:
    """A single-plane scanner: 181 beams over 90 degrees at 75 Hz (SICK LMS on Stanley), mounted on the
    roof at ``mount_m`` (x forward of the rear axle, y, z above the ground) and pitched down by ``tilt_deg``."""

    tilt_deg: float = 6.0
    mount_m: tuple[float, float, float] = (1.9, 0.0, 1.95)
    beams: int = 181
    resolution_deg: float = 0.5
    rate_hz: float = 75.0
    max_range_m: float = 40.0
    range_noise_m: float = 0.01
    sweep_fraction: float = 0.25  # part of the scan period the 90-degree sweep takes (mirror turns 360)

    def validate(self, name: str = "laser") -> None:
        if not 1 <= self.beams <= 2000:
            raise ParameterError(f"{name}: beams must be in 1..2000, got {self.beams}")
        if not 0 < self.resolution_deg * (self.beams - 1) <= 180 and self.beams > 1:
            raise ParameterError(f"{name}: field of view {self.resolution_deg * (self.beams - 1)} deg must be in (0, 180]")
        for field in ("rate_hz", "max_range_m"):
            if not getattr(self, field) > 0:
                raise ParameterError(f"{name}: {field} must be positive, got {getattr(self, field)}")
        if not self.range_noise_m >= 0 or not 0 <= self.sweep_fraction <= 1:
            raise ParameterError(f"{name}: range_noise_m must be >= 0 and sweep_fraction in [0, 1]")
        if self.rate_hz > 1000:
            raise ParameterError(f"{name}: rate_hz {self.rate_hz} above 1000 Hz is not a scanning laser")
        height = self.mount_m[2]
        if height <= 0:
            raise ParameterError(f"{name}: mounted at z = {height} m, it must be above the ground")
        tilt = np.radians(self.tilt_deg)
        if not 0 < tilt < np.pi / 2:
            raise ParameterError(f"{name}: tilt {self.tilt_deg} deg cannot see the ground; it must point down "
                                 "by between 0 and 90 degrees")
        reach = height / np.sin(tilt)
        if reach > self.max_range_m:
            raise ParameterError(
                f"{name}: tilted {self.tilt_deg} deg from {height} m up, the centre beam meets flat ground at "
                f"{reach:.1f} m, beyond the {self.max_range_m} m range: this laser cannot see the ground")

    def directions(self) -> np.ndarray:
        """Beam directions (beams, 3) in the laser frame (x along the centre beam, y left)."""
        half = self.resolution_deg * (self.beams - 1) / 2
        phi = np.radians(np.linspace(-half, half, self.beams))
        return np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])

    def mount_matrix(self) -> np.ndarray:
        """4 x 4 transform laser -> base_link (pitched down by tilt: REP-103 positive pitch)."""
        t = np.radians(self.tilt_deg)
        m = np.eye(4)
        m[:3, :3] = [[np.cos(t), 0.0, np.sin(t)], [0.0, 1.0, 0.0], [-np.sin(t), 0.0, np.cos(t)]]
        m[:3, 3] = self.mount_m
        return m


def laser_set(n: int) -> tuple[LaserConfig, ...]:
    """``n`` lasers pointing forward at different tilts (Stanley had five), nearest looks 6 degrees
    down; each tilt keeps its centre beam within range."""
    if n < 0:
        raise ParameterError(f"lasers must be >= 0, got {n}")
    if n > 8:
        raise ParameterError(f"lasers must be at most 8, got {n}")
    tilts = np.linspace(6.0, 10.0, n) if n > 1 else [6.0]
    return tuple(LaserConfig(tilt_deg=float(t), mount_m=(1.9, 0.25 * (i - (n - 1) / 2), 1.95))
                 for i, t in enumerate(tilts[:n]))


@njit(cache=True, error_model="numpy")
def _rot(roll, pitch, yaw, r):
    """ZYX (REP-103) rotation body -> world, written into r (3, 3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    r[0, 0] = cy * cp
    r[0, 1] = cy * sp * sr - sy * cr
    r[0, 2] = cy * sp * cr + sy * sr
    r[1, 0] = sy * cp
    r[1, 1] = sy * sp * sr + cy * cr
    r[1, 2] = sy * sp * cr - cy * sr
    r[2, 0] = -sp
    r[2, 1] = cp * sr
    r[2, 2] = cp * cr


@njit(cache=True, error_model="numpy")
def _interp_pose(t, t0, dt, pos, rpy, out_p, out_r):
    n = pos.shape[0]
    f = (t - t0) / dt
    i = int(np.floor(f))
    if i < 0:
        i, w = 0, 0.0
    elif i >= n - 1:
        i, w = n - 2, 1.0
    else:
        w = f - i
    for c in range(3):
        out_p[c] = pos[i, c] * (1 - w) + pos[i + 1, c] * w
        a0 = rpy[i, c]
        da = (rpy[i + 1, c] - a0 + np.pi) % (2 * np.pi) - np.pi
        out_r[c] = a0 + w * da
    return i


@njit(cache=True, error_model="numpy")
def _smooth_f(o, dvec, t, hint, cl, tile, params):
    x = o[0] + t * dvec[0]
    y = o[1] + t * dvec[1]
    s, d, hint = tr.to_sd(x, y, hint, cl)
    g = tr.interp_col(s, cl, tr.C_Z, params) + tr.smooth_relief(s, d, cl, tile, params)
    return o[2] + t * dvec[2] - g, s, d, hint


@njit(cache=True, error_model="numpy")
def _full_f(o, dvec, t, hint, cl, tile, stretches, items, params):
    x = o[0] + t * dvec[0]
    y = o[1] + t * dvec[1]
    s, d, hint = tr.to_sd(x, y, hint, cl)
    g = tr.height(s, d, cl, tile, stretches, items, params)
    return o[2] + t * dvec[2] - g, hint


@njit(cache=True, error_model="numpy")
def raycast(o, dvec, tmax, origin_hint, hint, cl, tile, stretches, items, bound, params):
    """Distance along the unit ray to the first ground hit, or -1 when none within tmax; and the
    centre-line segment near the hit (the next beam's ``hint``; ``origin_hint`` is near the origin).

    The smooth surface (elevation, side slopes, texture) is bracketed (from half way to where the ray
    meets the level of the ground below it, in strides of a quarter of the distance) and solved by the Illinois method; where
    rough features may lie (per-station bound) the band they can occupy is marched in 3 cm steps and
    the first crossing bisected. On grazing rays the root found may be a later crossing of the
    millimetre texture than the first (the point still lies on the surface).
    """
    fa, _, _, _ = _smooth_f(o, dvec, 0.0, origin_hint, cl, tile, params)
    ha = hint
    if fa <= 0.0 or dvec[2] >= 0.0:
        return -1.0, hint
    # bracket the smooth surface: from half way to where the ray meets the level of the ground below
    # it, stride out by a quarter of the distance (not to jump over a rise the ray only clips)
    a = 0.0
    b = min(0.5 * fa / -dvec[2], tmax)
    fb, _, _, hb = _smooth_f(o, dvec, b, ha, cl, tile, params)
    while fb > 0.0:
        if b >= tmax:
            return -1.0, hint
        a, fa, ha = b, fb, hb
        b = min(b + max(1.0, 0.25 * b), tmax)
        fb, _, _, hb = _smooth_f(o, dvec, b, ha, cl, tile, params)
    side = 0
    hm = hb
    t = b
    s = 0.0
    d = 0.0
    for _ in range(60):
        t = (a * fb - b * fa) / (fb - fa)
        ft, s, d, hm = _smooth_f(o, dvec, t, hm, cl, tile, params)
        if abs(ft) < 1e-5 or b - a < 1e-5:
            break
        if ft > 0:
            a, fa = t, ft
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            b, fb = t, ft
            if side == -1:
                fa *= 0.5
            side = -1
    bnd = tr.feature_bound(s, bound, params)
    if bnd <= 0.0 or abs(d) > params[tr.P_HALFW] + 0.5:
        return t, hm
    # slope of f along the ray near the smooth hit, for the band the features can occupy
    # (over +-1 m: the texture must not fake a steep slope and so a narrow band)
    t1 = max(t - 1.0, 0.0)
    t2 = min(t + 1.0, tmax)
    f1, _, _, _ = _smooth_f(o, dvec, t1, hm, cl, tile, params)
    f2, _, _, _ = _smooth_f(o, dvec, t2, hm, cl, tile, params)
    slope = max(abs(f2 - f1) / (t2 - t1), 0.02)
    lo = max(t - (bnd + 0.01) / slope, 0.0)
    hi = min(t + 2.0 * (bnd + 0.01) / slope, tmax)
    step = 0.03
    f0, hm = _full_f(o, dvec, lo, hm, cl, tile, stretches, items, params)
    while f0 <= 0.0 and lo > 0.0:  # a feature reaches above the band's start: back off
        lo = max(lo - 0.5, 0.0)
        f0, hm = _full_f(o, dvec, lo, hm, cl, tile, stretches, items, params)
    if f0 <= 0.0:
        return lo, hm
    prev = lo
    cur = lo
    while cur < hi:
        cur = min(cur + step, hi)
        fc, hm = _full_f(o, dvec, cur, hm, cl, tile, stretches, items, params)
        if fc <= 0.0:
            a, b = prev, cur
            for _ in range(14):
                mid = 0.5 * (a + b)
                fm, hm = _full_f(o, dvec, mid, hm, cl, tile, stretches, items, params)
                if fm > 0:
                    a = mid
                else:
                    b = mid
            return 0.5 * (a + b), hm
        prev = cur
    return t, hm


@njit(cache=True, error_model="numpy")
def cast_scans(scan_t, beam_dirs, mount, beam_dt, tmax, noise_sigma, noise, t0, dt, pos_true, rpy_true,
               station, pos_est, rpy_est, cl, tile, stretches, items, bound, params,
               out_xyz, out_t, out_beam, out_range, counts):
    """Cast every beam of every scan; write hits (world xyz by the estimated pose) and return the
    number written. ``counts[i]`` gets the number of returns of scan i."""
    nb = beam_dirs.shape[0]
    rm = mount[:3, :3]
    tm = mount[:3, 3]
    sweep = beam_dt * (nb - 1)
    # beam directions and mount offset in base_link
    lb = np.empty((nb, 3))
    for b in range(nb):
        for c in range(3):
            lb[b, c] = rm[c, 0] * beam_dirs[b, 0] + rm[c, 1] * beam_dirs[b, 1] + rm[c, 2] * beam_dirs[b, 2]
    p0 = np.empty(3)
    p1 = np.empty(3)
    q0 = np.empty(3)
    q1 = np.empty(3)
    r = np.empty(3)
    rt0 = np.empty((3, 3))
    rt1 = np.empty((3, 3))
    re0 = np.empty((3, 3))
    re1 = np.empty((3, 3))
    o = np.empty(3)
    dvec = np.empty(3)
    rot = np.empty((3, 3))
    w = 0
    for i in range(scan_t.shape[0]):
        start = w
        # poses at the start and end of the sweep; beams in between blend them (a sweep is 3 ms)
        k = _interp_pose(scan_t[i], t0, dt, pos_true, rpy_true, p0, r)
        _rot(r[0], r[1], r[2], rt0)
        _interp_pose(scan_t[i] + sweep, t0, dt, pos_true, rpy_true, p1, r)
        _rot(r[0], r[1], r[2], rt1)
        _interp_pose(scan_t[i], t0, dt, pos_est, rpy_est, q0, r)
        _rot(r[0], r[1], r[2], re0)
        _interp_pose(scan_t[i] + sweep, t0, dt, pos_est, rpy_est, q1, r)
        _rot(r[0], r[1], r[2], re1)
        origin_hint = tr.seg_index(station[k], params, cl.shape[0])
        hint = origin_hint
        for b in range(nb):
            wb = b / (nb - 1) if nb > 1 else 0.0
            for c in range(3):
                for e in range(3):
                    rot[c, e] = rt0[c, e] * (1.0 - wb) + rt1[c, e] * wb
            for c in range(3):
                o[c] = (p0[c] * (1.0 - wb) + p1[c] * wb
                        + rot[c, 0] * tm[0] + rot[c, 1] * tm[1] + rot[c, 2] * tm[2])
                dvec[c] = rot[c, 0] * lb[b, 0] + rot[c, 1] * lb[b, 1] + rot[c, 2] * lb[b, 2]
            rng_, hint = raycast(o, dvec, tmax, origin_hint, hint, cl, tile, stretches, items, bound, params)
            if rng_ < 0.0:
                continue
            meas = rng_ + noise_sigma * noise[i, b]
            if meas <= 0.0 or meas > tmax:
                continue
            # the point in base_link by the mount, then into the world by the estimated pose
            bx = tm[0] + meas * lb[b, 0]
            by = tm[1] + meas * lb[b, 1]
            bz = tm[2] + meas * lb[b, 2]
            for c in range(3):
                out_xyz[w, c] = (q0[c] * (1.0 - wb) + q1[c] * wb
                                 + (re0[c, 0] * (1.0 - wb) + re1[c, 0] * wb) * bx
                                 + (re0[c, 1] * (1.0 - wb) + re1[c, 1] * wb) * by
                                 + (re0[c, 2] * (1.0 - wb) + re1[c, 2] * wb) * bz)
            out_t[w] = scan_t[i] + b * beam_dt
            out_beam[w] = b
            out_range[w] = meas
            w += 1
        counts[i] = w - start
    return w
