"""The vehicle: four quarter cars (thesis eq. 2.1) under a rigid body, and a speed controller.

Each corner is the two-mass quarter car of the thesis: a quarter of the body (sprung mass) on a spring
``ks`` and damper ``cs``, above an axle (unsprung mass) on a tyre spring ``kt``. The equations are
linear, so they are integrated exactly for an input that is linear between 1 ms sub-steps (first-order
hold, from the matrix exponential). Body heave at the IMU (above the rear axle) is the mean of the rear
corners, pitch comes from front against rear over the wheelbase, roll from left against right over
the track. The speed controller follows a commanded speed, changing by at most +0.02 / -0.09 mph per
10 ms step (thesis 2.5).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit
from scipy.linalg import expm

from learn2drive.errors import ParameterError
from learn2drive.io.drive import MPH
from learn2drive.sim import terrain as tr


@dataclasses.dataclass(frozen=True)
class QuarterCar:
    """One corner: sprung (quarter body) mass, unsprung mass, suspension spring / damper, tyre spring.

    The defaults put the body resonance near 1.2 Hz and wheel hop near 12 Hz (thesis: 1-1.5 Hz and
    10-20 Hz) for a 2.2 t vehicle.
    """

    sprung_kg: float = 550.0
    unsprung_kg: float = 60.0
    ks: float = 35_000.0  # suspension spring, N/m
    cs: float = 2_800.0  # suspension damper, N s/m
    kt: float = 300_000.0  # tyre spring, N/m

    def validate(self) -> None:
        for name in ("sprung_kg", "unsprung_kg", "ks", "cs", "kt"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ParameterError(f"quarter car: {name} must be positive, got {v}")

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """State-space ``x' = A x + B u`` with x = (body z, body z', axle z, axle z'), u = road z."""
        ms, mu, ks, cs, kt = self.sprung_kg, self.unsprung_kg, self.ks, self.cs, self.kt
        a = np.array([[0.0, 1.0, 0.0, 0.0],
                      [-ks / ms, -cs / ms, ks / ms, cs / ms],
                      [0.0, 0.0, 0.0, 1.0],
                      [ks / mu, cs / mu, -(ks + kt) / mu, -cs / mu]])
        b = np.array([0.0, 0.0, 0.0, kt / mu])
        return a, b

    def natural_frequencies(self) -> tuple[float, float]:
        """Undamped body and wheel-hop frequencies (Hz), from the eigenvalues of the mass-spring system."""
        m = np.diag([self.sprung_kg, self.unsprung_kg])
        k = np.array([[self.ks, -self.ks], [-self.ks, self.ks + self.kt]])
        w2 = np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)
        return tuple(float(np.sqrt(x) / (2 * np.pi)) for x in w2)

    def thesis_amplitude(self, speed, spatial_freq, road_amplitude) -> np.ndarray:
        """Body acceleration amplitude of eq. 2.1 (infinitely stiff tyres) for a road sinusoid of
        ``spatial_freq`` (rad/m) and ``road_amplitude`` (m) at ``speed`` (m/s)."""
        w = np.asarray(speed, dtype=float) * spatial_freq
        ms, ks, cs = self.sprung_kg, self.ks, self.cs
        return w ** 2 * road_amplitude * np.sqrt(((cs * w) ** 2 + ks ** 2) / ((cs * w) ** 2 + (ks - ms * w ** 2) ** 2))

    def discretize(self, h: float) -> np.ndarray:
        """(4, 6) array [Phi | Gamma_u | Gamma_du]: exact step of length h for a linearly varying input:
        ``x1 = Phi x0 + Gamma_u u0 + Gamma_du (u1 - u0) / h``."""
        a, b = self.matrices()
        m = np.zeros((6, 6))
        m[:4, :4], m[:4, 4], m[4, 5] = a, b, 1.0
        e = expm(m * h)
        return np.column_stack([e[:4, :4], e[:4, 4], e[:4, 5]])

    def response(self, road: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """States (N, 4) and body accelerations (N,) for a road height sequence sampled every h s,
        starting at rest on the first height."""
        road = np.ascontiguousarray(road, dtype=np.float64)
        a, _ = self.matrices()
        return _response(road, self.discretize(h), np.ascontiguousarray(a[1]), h)


@njit(cache=True)
def _response(road, qm, arow, h):
    n = road.shape[0]
    x = np.zeros((n, 4))
    acc = np.zeros(n)
    x[0, 0] = road[0]
    x[0, 2] = road[0]
    for k in range(1, n):
        du = (road[k] - road[k - 1]) / h
        for r in range(4):
            v = qm[r, 4] * road[k - 1] + qm[r, 5] * du
            for c in range(4):
                v += qm[r, c] * x[k - 1, c]
            x[k, r] = v
        acc[k] = arow[0] * x[k, 0] + arow[1] * x[k, 1] + arow[2] * x[k, 2] + arow[3] * x[k, 3]
    return x, acc


@dataclasses.dataclass(frozen=True)
class VehicleConfig:
    """Geometry, suspension and the speed controller's limits per 10 ms step (thesis 2.5)."""

    corner: QuarterCar = QuarterCar()
    track_m: float = 1.65
    wheelbase_m: float = 2.85
    speed_up_mph_per_step: float = 0.02
    speed_down_mph_per_step: float = 0.09
    min_speed_mph: float = 1.0  # the controller never targets less, so every run reaches the end
    rate_hz: float = 100.0
    substeps: int = 10  # quarter-car integration steps per sample (1 ms at 100 Hz)

    def validate(self) -> None:
        self.corner.validate()
        for name in ("track_m", "wheelbase_m", "speed_up_mph_per_step", "speed_down_mph_per_step",
                     "min_speed_mph", "rate_hz"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ParameterError(f"vehicle: {name} must be positive, got {v}")
        if not 1 <= int(self.substeps) <= 100:
            raise ParameterError(f"vehicle: substeps must be in 1..100, got {self.substeps}")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


# record columns: one row per 100 Hz sample
(R_T, R_S, R_V, R_A, R_X, R_Y, R_Z, R_ROLL, R_PITCH, R_YAW, R_WX, R_WY, R_WZ, R_HEAVE_ACC, R_BODY_ACC,
 R_FX, R_FY, R_FZ, R_AX, R_AY, R_AZ, R_GX, R_GY, R_GZ, R_UL, R_UR, R_DL, R_DR, R_SL, R_SR, R_LIMIT, R_CMD,
 R_VZ) = range(33)
N_REC = 33
# state vector
S_S, S_V, S_A, S_PHASE = 0, 1, 2, 3
S_Q = 4  # 4 corners x (body z, body z', axle z, axle z'): RL, RR, FL, FR
S_U = 20  # road input per corner at the current time
S_BIAS = 24  # accel bias (3), gyro bias (3)
N_STATE = 30
# vehicle parameter vector
(V_DT, V_NSUB, V_HTRACK, V_WB, V_UP, V_DOWN, V_VMIN, V_KS_MS, V_CS_MS, V_LENGTH) = range(10)
# imu parameter vector
(I_ASIG, I_GSIG, I_ABW, I_GBW, I_VIB0, I_VIB1, I_VF0, I_VF1, I_VFMAX, I_G) = range(10)
N_NOISE = 12


def vehicle_params(config: VehicleConfig, length: float) -> np.ndarray:
    c = config.corner
    return np.array([config.dt, float(config.substeps), config.track_m / 2, config.wheelbase_m,
                     config.speed_up_mph_per_step * MPH, config.speed_down_mph_per_step * MPH,
                     config.min_speed_mph * MPH, c.ks / c.sprung_kg, c.cs / c.sprung_kg, length])


def initial_state(route: tr.Route, config: VehicleConfig, imu_bias: np.ndarray) -> np.ndarray:
    """At rest at station 0, every corner settled on the road under it."""
    state = np.zeros(N_STATE)
    arrays = route.arrays
    for c in range(4):
        s_w, d_w = _corner_place(0.0, c, route.cl, route.params, config.track_m / 2, config.wheelbase_m)
        u = tr.relief(s_w, d_w, arrays[0], arrays[1], arrays[2], arrays[3], arrays[5])
        state[S_Q + 4 * c] = state[S_Q + 4 * c + 2] = state[S_U + c] = u
    state[S_BIAS:S_BIAS + 6] = imu_bias
    return state


@njit(cache=True)
def _corner_place(s, c, cl, params, htrack, wb):
    """(station, lateral offset) of corner c (0 RL, 1 RR, 2 FL, 3 FR) when the rear axle is at s."""
    sw = s + (wb if c >= 2 else 0.0)
    d = tr.interp_col(sw, cl, tr.C_WANDER, params) + (htrack if c % 2 == 0 else -htrack)
    return sw, d


@njit(cache=True)
def advance(rec, k, kmax, state, plan_v, plan_ds, cl, tile, stretches, items, params, qm, vp, noise, noise_k0, ip):
    """Follow a speed plan (m/s every ``plan_ds`` m of station): record sample k, step to k + 1, and
    so on until the route ends or kmax; returns (next k, finished)."""
    length = vp[V_LENGTH]
    while k < kmax:
        s = state[S_S]
        record(rec, k, state, cl, params, vp, noise[k - noise_k0], ip)
        if s >= length:
            return k + 1, True
        j = int(s / plan_ds)
        if j >= plan_v.shape[0] - 1:
            cmd = plan_v[plan_v.shape[0] - 1]
        else:
            w = s / plan_ds - j
            cmd = plan_v[j] * (1.0 - w) + plan_v[j + 1] * w
        rec[k, R_CMD] = step(state, cmd, cl, tile, stretches, items, params, qm, vp, noise[k - noise_k0], ip)
        k += 1
    return k, False


@njit(cache=True)
def step(state, cmd, cl, tile, stretches, items, params, qm, vp, nz, ip):
    """Advance the state by one sample period under a commanded speed; returns the command as used
    (at least the minimum speed). The controller changes speed by at most +up / -down per step."""
    dt = vp[V_DT]
    nsub = int(vp[V_NSUB])
    h = dt / nsub
    htrack = vp[V_HTRACK]
    wb = vp[V_WB]
    x = np.empty(4)
    s = state[S_S]
    v = state[S_V]
    cmd = max(cmd, vp[V_VMIN])
    dv = min(max(cmd - v, -vp[V_DOWN]), vp[V_UP])
    a = dv / dt
    for j in range(1, nsub + 1):
        tau = j * h
        sj = s + v * tau + 0.5 * a * tau * tau
        for c in range(4):
            sw, dw = _corner_place(sj, c, cl, params, htrack, wb)
            u1 = tr.relief(sw, dw, cl, tile, stretches, items, params)
            u0 = state[S_U + c]
            du = (u1 - u0) / h
            base = S_Q + 4 * c
            for r in range(4):
                val = qm[r, 4] * u0 + qm[r, 5] * du
                for q in range(4):
                    val += qm[r, q] * state[base + q]
                x[r] = val
            for r in range(4):
                state[base + r] = x[r]
            state[S_U + c] = u1
    state[S_S] = s + (v + 0.5 * dv) * dt
    state[S_V] = v + dv
    state[S_A] = a
    # the driveline phase and the IMU biases advance with the clock
    f = min(ip[I_VF0] + ip[I_VF1] * state[S_V], ip[I_VFMAX])
    state[S_PHASE] = (state[S_PHASE] + 2.0 * np.pi * f * dt) % (2.0 * np.pi)
    sq = np.sqrt(dt)
    for i in range(3):
        state[S_BIAS + i] += ip[I_ABW] * sq * nz[6 + i]
        state[S_BIAS + 3 + i] += ip[I_GBW] * sq * nz[9 + i]
    return cmd


@njit(cache=True)
def record(rec, k, state, cl, params, vp, nz, ip):
    """Row k of ``rec``: the true pose, rates and accelerations of the state, and the IMU's reading
    of them (driveline vibration, bias, white noise ``nz``)."""
    dt = vp[V_DT]
    htrack = vp[V_HTRACK]
    wb = vp[V_WB]
    ks_ms = vp[V_KS_MS]
    cs_ms = vp[V_CS_MS]
    s = state[S_S]
    v = state[S_V]
    a = state[S_A]
    rec[k, R_T] = k * dt
    rec[k, R_S] = s
    rec[k, R_V] = v
    rec[k, R_A] = a
    wander = tr.interp_col(s, cl, tr.C_WANDER, params)
    x, y = tr.to_xy(s, wander, cl, params)
    i = tr.seg_index(s, params, cl.shape[0])
    dwander = (cl[i + 1, tr.C_WANDER] - cl[i, tr.C_WANDER]) / params[tr.P_DS]
    yaw = np.arctan2(cl[i, tr.C_TY], cl[i, tr.C_TX]) + np.arctan(dwander)
    grade = tr.interp_col(s, cl, tr.C_GRADE, params)
    dgrade = tr.interp_col(s, cl, tr.C_DGRADE, params)
    curv = tr.interp_col(s, cl, tr.C_CURV, params)
    zc = [state[S_Q + 4 * c] for c in range(4)]
    wc = [state[S_Q + 4 * c + 1] for c in range(4)]
    acc = [-ks_ms * (state[S_Q + 4 * c] - state[S_Q + 4 * c + 2]) - cs_ms * (state[S_Q + 4 * c + 1] - state[S_Q + 4 * c + 3])
           for c in range(4)]
    heave = 0.5 * (zc[0] + zc[1])
    roll = 0.25 * ((zc[0] - zc[1]) + (zc[2] - zc[3])) / htrack
    pitch = -np.arctan(grade) + (heave - 0.5 * (zc[2] + zc[3])) / wb
    droll = 0.25 * ((wc[0] - wc[1]) + (wc[2] - wc[3])) / htrack
    dpitch = -v * dgrade / (1.0 + grade * grade) + (0.5 * (wc[0] + wc[1]) - 0.5 * (wc[2] + wc[3])) / wb
    dyaw = v * curv
    heave_acc = 0.5 * (acc[0] + acc[1])
    body_acc = heave_acc + v * v * dgrade + a * grade
    rec[k, R_X] = x
    rec[k, R_Y] = y
    rec[k, R_Z] = tr.interp_col(s, cl, tr.C_Z, params) + heave
    rec[k, R_ROLL] = roll
    rec[k, R_PITCH] = pitch
    rec[k, R_YAW] = (yaw + np.pi) % (2.0 * np.pi) - np.pi
    rec[k, R_VZ] = v * grade + 0.5 * (wc[0] + wc[1])
    # body angular rate from the ZYX Euler rates
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    rec[k, R_WX] = droll - dyaw * sp
    rec[k, R_WY] = dpitch * cr + dyaw * cp * sr
    rec[k, R_WZ] = -dpitch * sr + dyaw * cp * cr
    rec[k, R_HEAVE_ACC] = heave_acc
    rec[k, R_BODY_ACC] = body_acc
    # specific force in the level, heading-aligned frame, rotated into the body (R_y(pitch) R_x(roll))^T
    fx = a
    fy = v * v * curv
    fz = body_acc + ip[I_G]
    bx = cp * fx - sp * fz
    bz0 = sp * fx + cp * fz
    by = cr * fy + sr * bz0
    bz = -sr * fy + cr * bz0
    rec[k, R_FX] = bx
    rec[k, R_FY] = by
    rec[k, R_FZ] = bz
    amp = ip[I_VIB0] + ip[I_VIB1] * v
    ph = state[S_PHASE]
    vib = amp * (np.sin(ph) + 0.5 * np.sin(2.0 * ph + 1.0))
    rec[k, R_AX] = bx + 0.3 * vib + state[S_BIAS] + ip[I_ASIG] * nz[0]
    rec[k, R_AY] = by + 0.3 * vib + state[S_BIAS + 1] + ip[I_ASIG] * nz[1]
    rec[k, R_AZ] = bz + vib + state[S_BIAS + 2] + ip[I_ASIG] * nz[2]
    rec[k, R_GX] = rec[k, R_WX] + state[S_BIAS + 3] + ip[I_GSIG] * nz[3]
    rec[k, R_GY] = rec[k, R_WY] + state[S_BIAS + 4] + ip[I_GSIG] * nz[4]
    rec[k, R_GZ] = rec[k, R_WZ] + state[S_BIAS + 5] + ip[I_GSIG] * nz[5]
    rec[k, R_UL] = state[S_U + 0]
    rec[k, R_UR] = state[S_U + 1]
    sl, dl = _corner_place(s, 0, cl, params, htrack, wb)
    sr_, dr = _corner_place(s, 1, cl, params, htrack, wb)
    rec[k, R_SL] = sl
    rec[k, R_SR] = sr_
    rec[k, R_DL] = dl
    rec[k, R_DR] = dr
