"""Every numba kernel of the simulator, with the array layouts they share.

They live in one file on purpose: numba's on-disk cache is checked against the source file of each
compiled function only, so a kernel calling a kernel of another file would keep running the old
code of its callee after an edit there. Kept together, any edit recompiles them all.

Layouts: the centre-line table (columns ``C_*``), the rough stretches (``T_*``) and the road's
scalar parameters (``P_*``) of :mod:`learn2drive.sim.terrain`; the vehicle's per-sample record
(``R_*``), state (``S_*``), parameters (``V_*``) and the IMU's parameters (``I_*``) of
:mod:`learn2drive.sim.vehicle`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# roughness kind codes (indices into terrain.KINDS)
WASHBOARD, POTHOLES, ROCKS, RUTS = 1, 2, 3, 4
RUT_HALF_GAUGE = 0.82  # half the distance between the two ruts a typical vehicle wears, m
RUT_WIDTH = 0.25  # width scale of a rut (Gaussian), m
TEXTURE_RMS = 0.02  # rms of the broadband relief of a rough stretch at severity 1, m
# tyre contact length over which the tyre envelops the road (an SUV tyre's patch, ~12 cm), m
CONTACT_M = 0.12
N_CONTACT = 5  # road heights averaged over the contact length

# centre-line table columns
C_S, C_X, C_Y, C_Z, C_TX, C_TY, C_LEN, C_GRADE, C_DGRADE, C_CURV, C_LEFT, C_RIGHT, C_WANDER = range(
    13
)
N_COLS = 13
# stretch table columns
T_S0, T_S1, T_KIND, T_AMP, T_WAVE, T_PHASE, T_CENTRE, T_SEV = range(8)
# road scalar parameters
P_SMIN, P_DS, P_HALFW, P_OFFROAD, P_RMAX, P_TILE_CELL, P_BIN, P_LENGTH = range(8)

# vehicle record columns: one row per 100 Hz sample
(
    R_T,
    R_S,
    R_V,
    R_A,
    R_X,
    R_Y,
    R_Z,
    R_ROLL,
    R_PITCH,
    R_YAW,
    R_WX,
    R_WY,
    R_WZ,
    R_HEAVE_ACC,
    R_BODY_ACC,
    R_FX,
    R_FY,
    R_FZ,
    R_AX,
    R_AY,
    R_AZ,
    R_GX,
    R_GY,
    R_GZ,
    R_UL,
    R_UR,
    R_DL,
    R_DR,
    R_SL,
    R_SR,
    R_LIMIT,
    R_CMD,
    R_VZ,
) = range(33)
N_REC = 33
# vehicle state vector
S_S, S_V, S_A, S_PHASE = 0, 1, 2, 3
S_Q = 4  # 4 corners x (body z, body z', axle z, axle z'): RL, RR, FL, FR
S_U = 20  # road input per corner at the current time
S_BIAS = 24  # accel bias (3), gyro bias (3)
S_GROUND = 30  # the road height right under the rear left and right wheel centres
N_STATE = 32
# vehicle parameter vector
(V_DT, V_NSUB, V_HTRACK, V_WB, V_UP, V_DOWN, V_VMIN, V_KS_MS, V_CS_MS, V_LENGTH) = range(10)
# imu parameter vector
(I_ASIG, I_GSIG, I_ABW, I_GBW, I_VIB0, I_VIB1, I_VF0, I_VF1, I_VFMAX, I_G) = range(10)
N_NOISE = 12  # IMU noise draws per sample: white accel (3), gyro (3), bias walks (6)


# ---------------------------------------------------------------- height field and route
# coordinates


@njit(cache=True, error_model="numpy")
def seg_index(s, params, n):
    """Centre-line segment holding station s."""
    i = int((s - params[P_SMIN]) / params[P_DS])
    return min(max(i, 0), n - 2)


@njit(cache=True, error_model="numpy")
def to_xy(s, d, cl, params):
    i = seg_index(s, params, cl.shape[0])
    u = s - cl[i, C_S]
    return (
        cl[i, C_X] + u * cl[i, C_TX] - d * cl[i, C_TY],
        cl[i, C_Y] + u * cl[i, C_TY] + d * cl[i, C_TX],
    )


@njit(cache=True, error_model="numpy")
def to_sd(x, y, hint, cl):
    """(s, d, segment) of a world point, from segment ``hint``: a few jumps by the along-track
    offset (Newton-like on curves), then single steps until the point projects into its segment."""
    n = cl.shape[0]
    i = min(max(hint, 0), n - 2)
    moved = 0
    dx = x - cl[i, C_X]
    dy = y - cl[i, C_Y]
    u = dx * cl[i, C_TX] + dy * cl[i, C_TY]
    for it in range(100000):
        below = u < 0.0 and i > 0
        above = u >= cl[i, C_LEN] and i < n - 2
        if not (below or above):
            break
        jump = int(np.floor(u / cl[i, C_LEN]))
        if it < 8 and (jump > 1 or jump < -1):
            i = min(max(i + jump, 0), n - 2)
        elif below and moved <= 0:
            i -= 1
            moved = -1
        elif above and moved >= 0:
            i += 1
            moved = 1
        else:
            break
        dx = x - cl[i, C_X]
        dy = y - cl[i, C_Y]
        u = dx * cl[i, C_TX] + dy * cl[i, C_TY]
    d = -dx * cl[i, C_TY] + dy * cl[i, C_TX]
    return cl[i, C_S] + u, d, i


@njit(cache=True, error_model="numpy")
def interp_col(s, cl, col, params):
    i = seg_index(s, params, cl.shape[0])
    w = (s - cl[i, C_S]) / params[P_DS]
    w = min(max(w, 0.0), 1.0)
    return cl[i, col] * (1.0 - w) + cl[i + 1, col] * w


@njit(cache=True, error_model="numpy")
def _tile_at(s, d, tile, cell):
    """Bilinear lookup in a periodic tile (its sides are powers of two: wrap by bit mask)."""
    ns, nd = tile.shape
    fs = s / cell
    fd = d / cell
    i0 = int(np.floor(fs))
    j0 = int(np.floor(fd))
    a = fs - i0
    b = fd - j0
    i0 &= ns - 1
    j0 &= nd - 1
    i1 = (i0 + 1) & (ns - 1)
    j1 = (j0 + 1) & (nd - 1)
    return (1 - a) * ((1 - b) * tile[i0, j0] + b * tile[i0, j1]) + a * (
        (1 - b) * tile[i1, j0] + b * tile[i1, j1]
    )


@njit(cache=True, error_model="numpy")
def smooth_relief(s, d, cl, tile, params):
    """Terrain beside the road (side slope, C1 ramp over 1 m) and the micro texture (``tile[0]``),
    m."""
    hw = params[P_HALFW]
    ad = abs(d)
    h = 0.0
    if ad > hw:
        u = ad - hw
        slope = interp_col(s, cl, C_LEFT if d > 0 else C_RIGHT, params)
        h += slope * (u * u / 2.0 if u < 1.0 else u - 0.5)
    off = min(max(ad - hw, 0.0), 1.0)
    h += _tile_at(s, d, tile[0], params[P_TILE_CELL]) * (1.0 + (params[P_OFFROAD] - 1.0) * off)
    return h


@njit(cache=True, error_model="numpy")
def _taper(x, width):
    if x >= width:
        return 1.0
    if x <= 0.0:
        return 0.0
    t = x / width
    return t * t * (3.0 - 2.0 * t)


@njit(cache=True, error_model="numpy")
def feature_relief(s, d, tile, stretches, items, params):
    """Height of the rough features at (s, d), m (zero off the road and outside stretches): the
    stretch's broadband relief (``tile[1]``, unit rms, scaled by severity) plus its kind's
    features."""
    hw = params[P_HALFW]
    if abs(d) > hw or stretches.shape[0] == 0:
        return 0.0
    j = np.searchsorted(stretches[:, T_S0], s, side="right") - 1
    if j < 0 or s >= stretches[j, T_S1]:
        return 0.0
    s0 = stretches[j, T_S0]
    s1 = stretches[j, T_S1]
    kind = int(stretches[j, T_KIND])
    amp = stretches[j, T_AMP]
    edge = _taper(hw - abs(d), 0.3)
    texture = (
        TEXTURE_RMS
        * stretches[j, T_SEV]
        * edge
        * _taper(s - s0, 3.0)
        * _taper(s1 - s, 3.0)
        * _tile_at(s, d, tile[1], params[P_TILE_CELL])
    )
    if kind == WASHBOARD:
        taper = _taper(s - s0, 2.0) * _taper(s1 - s, 2.0)
        return texture + amp * taper * edge * np.sin(
            2.0 * np.pi * (s - s0) / stretches[j, T_WAVE] + stretches[j, T_PHASE]
        )
    if kind == RUTS:
        taper = _taper(s - s0, 3.0) * _taper(s1 - s, 3.0)
        c = stretches[j, T_CENTRE]
        gl = (d - c - RUT_HALF_GAUGE) / RUT_WIDTH
        gr = (d - c + RUT_HALF_GAUGE) / RUT_WIDTH
        depth = amp * (
            1.0 + 0.3 * np.sin(2.0 * np.pi * s / stretches[j, T_WAVE] + stretches[j, T_PHASE])
        )
        return texture - depth * taper * (np.exp(-gl * gl) + np.exp(-gr * gr))
    # potholes (flat bottom, steep walls) and rocks (domes)
    rmax = params[P_RMAX]
    k = np.searchsorted(items[:, 0], s - rmax)
    h = texture
    n = items.shape[0]
    while k < n and items[k, 0] <= s + rmax:
        ds = s - items[k, 0]
        dd = d - items[k, 1]
        r = items[k, 2]
        rho2 = (ds * ds + dd * dd) / (r * r)
        if rho2 < 1.0:
            hk = items[k, 3]
            if hk < 0.0:
                q = np.sqrt(rho2)
                h += hk * _taper(1.0 - q, 0.25)
            else:
                h += hk * (1.0 - rho2)
        k += 1
    return h


@njit(cache=True, error_model="numpy")
def relief(s, d, cl, tile, stretches, items, params):
    """Height above the centre-line elevation at (s, d), m: what a tyre at (s, d) rides on."""
    return smooth_relief(s, d, cl, tile, params) + feature_relief(
        s, d, tile, stretches, items, params
    )


@njit(cache=True, error_model="numpy")
def tyre_relief(s, d, cl, tile, stretches, items, params):
    """What the tyre at (s, d) rides on: the relief averaged over its contact length. A tyre
    envelops the road, so millimetre texture and sharp edges reach the axle smoothed over the
    patch."""
    h = 0.0
    for i in range(N_CONTACT):
        h += relief(
            s + CONTACT_M * ((i + 0.5) / N_CONTACT - 0.5), d, cl, tile, stretches, items, params
        )
    return h / N_CONTACT


@njit(cache=True, error_model="numpy")
def height(s, d, cl, tile, stretches, items, params):
    return interp_col(s, cl, C_Z, params) + relief(s, d, cl, tile, stretches, items, params)


@njit(cache=True, error_model="numpy")
def feature_bound(s, bound, params):
    i = int((s - params[P_SMIN]) / params[P_BIN])
    if i < 0 or i >= bound.shape[0]:
        return 0.0
    return bound[i]


@njit(cache=True, error_model="numpy")
def _height_many(s, d, cl, tile, stretches, items, bound, params, out):
    for k in range(s.shape[0]):
        out[k] = height(s[k], d[k], cl, tile, stretches, items, params)


@njit(cache=True, error_model="numpy")
def _to_xy_many(s, d, cl, params, out):
    for k in range(s.shape[0]):
        x, y = to_xy(s[k], d[k], cl, params)
        out[k, 0] = x
        out[k, 1] = y


@njit(cache=True, error_model="numpy")
def _to_sd_many(x, y, hint, cl, out):
    for k in range(x.shape[0]):
        s, d, _ = to_sd(x[k], y[k], hint[k], cl)
        out[k, 0] = s
        out[k, 1] = d


# ---------------------------------------------------------------- vehicle


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
def _corner_place(s, c, cl, params, htrack, wb):
    """(station, lateral offset) of corner c (0 RL, 1 RR, 2 FL, 3 FR) when the rear axle is at s."""
    sw = s + (wb if c >= 2 else 0.0)
    d = interp_col(sw, cl, C_WANDER, params) + (htrack if c % 2 == 0 else -htrack)
    return sw, d


@njit(cache=True, error_model="numpy")
def advance(
    rec,
    k,
    kmax,
    state,
    plan_v,
    plan_ds,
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
):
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
        rec[k, R_CMD] = step(
            state, cmd, cl, tile, stretches, items, params, qm, vp, noise[k - noise_k0], ip
        )
        k += 1
    return k, False


@njit(cache=True, error_model="numpy")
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
            u1 = tyre_relief(sw, dw, cl, tile, stretches, items, params)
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
    for c in range(2):
        sw, dw = _corner_place(state[S_S], c, cl, params, htrack, wb)
        state[S_GROUND + c] = relief(sw, dw, cl, tile, stretches, items, params)
    state[S_A] = a
    # the driveline phase and the IMU biases advance with the clock
    f = min(ip[I_VF0] + ip[I_VF1] * state[S_V], ip[I_VFMAX])
    state[S_PHASE] = (state[S_PHASE] + 2.0 * np.pi * f * dt) % (2.0 * np.pi)
    sq = np.sqrt(dt)
    for i in range(3):
        state[S_BIAS + i] += ip[I_ABW] * sq * nz[6 + i]
        state[S_BIAS + 3 + i] += ip[I_GBW] * sq * nz[9 + i]
    return cmd


@njit(cache=True, error_model="numpy")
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
    wander = interp_col(s, cl, C_WANDER, params)
    x, y = to_xy(s, wander, cl, params)
    i = seg_index(s, params, cl.shape[0])
    dwander = (cl[i + 1, C_WANDER] - cl[i, C_WANDER]) / params[P_DS]
    yaw = np.arctan2(cl[i, C_TY], cl[i, C_TX]) + np.arctan(dwander)
    grade = interp_col(s, cl, C_GRADE, params)
    dgrade = interp_col(s, cl, C_DGRADE, params)
    curv = interp_col(s, cl, C_CURV, params)
    zc = [state[S_Q + 4 * c] for c in range(4)]
    wc = [state[S_Q + 4 * c + 1] for c in range(4)]
    acc = [
        -ks_ms * (state[S_Q + 4 * c] - state[S_Q + 4 * c + 2])
        - cs_ms * (state[S_Q + 4 * c + 1] - state[S_Q + 4 * c + 3])
        for c in range(4)
    ]
    heave = 0.5 * (zc[0] + zc[1])
    roll = 0.25 * ((zc[0] - zc[1]) + (zc[2] - zc[3])) / htrack
    pitch = -np.arctan(grade) + (heave - 0.5 * (zc[2] + zc[3])) / wb
    droll = 0.25 * ((wc[0] - wc[1]) + (wc[2] - wc[3])) / htrack
    dpitch = (
        -v * dgrade / (1.0 + grade * grade) + (0.5 * (wc[0] + wc[1]) - 0.5 * (wc[2] + wc[3])) / wb
    )
    dyaw = v * curv
    heave_acc = 0.5 * (acc[0] + acc[1])
    body_acc = heave_acc + v * v * dgrade + a * grade
    rec[k, R_X] = x
    rec[k, R_Y] = y
    rec[k, R_Z] = interp_col(s, cl, C_Z, params) + heave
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
    # specific force in the level, heading-aligned frame, rotated into the body (R_y(pitch)
    # R_x(roll))^T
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
    rec[k, R_UL] = state[S_GROUND + 0]
    rec[k, R_UR] = state[S_GROUND + 1]
    sl, dl = _corner_place(s, 0, cl, params, htrack, wb)
    sr_, dr = _corner_place(s, 1, cl, params, htrack, wb)
    rec[k, R_SL] = sl
    rec[k, R_SR] = sr_
    rec[k, R_DL] = dl
    rec[k, R_DR] = dr


# ---------------------------------------------------------------- lasers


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
    s, d, hint = to_sd(x, y, hint, cl)
    g = interp_col(s, cl, C_Z, params) + smooth_relief(s, d, cl, tile, params)
    return o[2] + t * dvec[2] - g, s, d, hint


@njit(cache=True, error_model="numpy")
def _full_f(o, dvec, t, hint, cl, tile, stretches, items, params):
    x = o[0] + t * dvec[0]
    y = o[1] + t * dvec[1]
    s, d, hint = to_sd(x, y, hint, cl)
    g = height(s, d, cl, tile, stretches, items, params)
    return o[2] + t * dvec[2] - g, hint


#: Grid cells of the laser's wheel corridor are keyed ``ix * _CELL_ROW + iy``, the indices clipped
#: to +-_CELL_CLIP so that keys never collide or overflow.
_CELL_ROW = 2**32
_CELL_CLIP = 2**30


@njit(cache=True, error_model="numpy")
def cell_key(x, y, cell):
    """Key of the grid cell of side ``cell`` holding (x, y)."""
    ix = min(max(np.floor(x / cell), -_CELL_CLIP), _CELL_CLIP)
    iy = min(max(np.floor(y / cell), -_CELL_CLIP), _CELL_CLIP)
    return np.int64(ix) * _CELL_ROW + np.int64(iy)


@njit(cache=True, error_model="numpy")
def corridor_keys(xy, cell):
    """Sorted keys of every cell within one cell (in x and in y) of the cell of a point of ``xy``
    (n, 2): a point within ``cell`` of one of them lies in one of these cells."""
    out = np.empty(9 * xy.shape[0], np.int64)
    k = 0
    for i in range(xy.shape[0]):
        base = cell_key(xy[i, 0], xy[i, 1], cell)
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                out[k] = base + dx * _CELL_ROW + dy
                k += 1
    return np.unique(out)


@njit(cache=True, error_model="numpy")
def _may_be_near(a, b, m0, m1, keys, cell):
    """Whether the x-y point ``a + m b`` lies in a cell of ``keys`` for some m of [m0, m1]: tested
    every ``cell / 2`` (or less) of the segment, so a point of it within ``cell * 3 / 4`` of a point
    that :func:`corridor_keys` marked is always found."""
    lx = b[0] * (m1 - m0)
    ly = b[1] * (m1 - m0)
    n = int(np.sqrt(lx * lx + ly * ly) / (0.5 * cell)) + 1
    for k in range(n + 1):
        m = m0 + (m1 - m0) * (k / n)
        key = cell_key(a[0] + m * b[0], a[1] + m * b[1], cell)
        j = np.searchsorted(keys, key)
        if j < keys.shape[0] and keys[j] == key:
            return True
    return False


@njit(cache=True, error_model="numpy")
def raycast(
    o,
    dvec,
    tmax,
    origin_hint,
    hint,
    cl,
    tile,
    stretches,
    items,
    bound,
    params,
    near_a,
    near_b,
    noise_m,
    keys,
    cell,
):
    """Distance along the unit ray to the first ground hit, or -1 when none within tmax; and the
    centre-line segment near the hit on the smooth surface (the next beam's ``hint``;
    ``origin_hint`` is near the origin).

    With ``keys`` (cells of :func:`corridor_keys`, side ``cell``) it returns -2 for a beam whose
    point (x-y ``near_a + (range + noise_m) near_b``, as the caller places it) lies outside those
    cells wherever the rough features could put the hit, deciding this before marching through
    them; an empty ``keys`` keeps every beam. The hint does not depend on the march, so a dropped
    beam leaves the next beam's hit as it would have been.

    The smooth surface (elevation, side slopes, texture) is bracketed (from half way to where the
    ray meets the level of the ground below it, in strides of a quarter of the distance) and solved
    by the Illinois method; where rough features may lie (per-station bound) the band they can
    occupy is marched in 3 cm steps and the first crossing bisected. On grazing rays the root found
    may be a later crossing of the millimetre texture than the first (the point still lies on the
    surface).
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
    hs = hm
    near = keys.shape[0] > 0
    bnd = feature_bound(s, bound, params)
    if bnd <= 0.0 or abs(d) > params[P_HALFW] + 0.5:
        if near and not _may_be_near(near_a, near_b, t + noise_m, t + noise_m, keys, cell):
            return -2.0, hs
        return t, hs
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
    # the march returns a range in [lo, hi] unless it must back off first
    if (
        near
        and f0 > 0.0
        and not _may_be_near(near_a, near_b, lo + noise_m, hi + noise_m, keys, cell)
    ):
        return -2.0, hs
    while f0 <= 0.0 and lo > 0.0:  # a feature reaches above the band's start: back off
        lo = max(lo - 0.5, 0.0)
        f0, hm = _full_f(o, dvec, lo, hm, cl, tile, stretches, items, params)
    if f0 <= 0.0:
        return lo, hs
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
            return 0.5 * (a + b), hs
        prev = cur
    return t, hs


@njit(cache=True, error_model="numpy")
def _cast_scan(
    i,
    scan_t,
    lb,
    tm,
    beam_dt,
    sweep,
    tmax,
    noise_sigma,
    noise,
    t0,
    dt,
    pos_true,
    rpy_true,
    station,
    pos_est,
    rpy_est,
    cl,
    tile,
    stretches,
    items,
    bound,
    params,
    xyz,
    bt,
    beam,
    rng_out,
    at,
    keys,
    cell,
):
    """Cast the beams of scan ``i``; its hits go to rows ``at``, ``at + 1``, ... of the outputs
    (world xyz by the estimated pose, time, beam, range); returns how many. With ``keys``, only
    the beams whose point may lie in those cells (:func:`raycast`)."""
    nb = lb.shape[0]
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
    near_a = np.zeros(2)
    near_b = np.zeros(2)
    # poses at the start and end of the sweep; beams in between blend them (a sweep is 3 ms)
    k = _interp_pose(scan_t[i], t0, dt, pos_true, rpy_true, p0, r)
    _rot(r[0], r[1], r[2], rt0)
    _interp_pose(scan_t[i] + sweep, t0, dt, pos_true, rpy_true, p1, r)
    _rot(r[0], r[1], r[2], rt1)
    _interp_pose(scan_t[i], t0, dt, pos_est, rpy_est, q0, r)
    _rot(r[0], r[1], r[2], re0)
    _interp_pose(scan_t[i] + sweep, t0, dt, pos_est, rpy_est, q1, r)
    _rot(r[0], r[1], r[2], re1)
    origin_hint = seg_index(station[k], params, cl.shape[0])
    hint = origin_hint
    w = at
    for b in range(nb):
        wb = b / (nb - 1) if nb > 1 else 0.0
        for c in range(3):
            for e in range(3):
                rot[c, e] = rt0[c, e] * (1.0 - wb) + rt1[c, e] * wb
        for c in range(3):
            o[c] = (
                p0[c] * (1.0 - wb)
                + p1[c] * wb
                + rot[c, 0] * tm[0]
                + rot[c, 1] * tm[1]
                + rot[c, 2] * tm[2]
            )
            dvec[c] = rot[c, 0] * lb[b, 0] + rot[c, 1] * lb[b, 1] + rot[c, 2] * lb[b, 2]
        if keys.shape[0]:
            # the point's x-y by the estimated pose is near_a + measured range * near_b
            for c in range(2):
                near_a[c] = q0[c] * (1.0 - wb) + q1[c] * wb
                near_b[c] = 0.0
                for e in range(3):
                    re = re0[c, e] * (1.0 - wb) + re1[c, e] * wb
                    near_a[c] += re * tm[e]
                    near_b[c] += re * lb[b, e]
        rng_, hint = raycast(
            o,
            dvec,
            tmax,
            origin_hint,
            hint,
            cl,
            tile,
            stretches,
            items,
            bound,
            params,
            near_a,
            near_b,
            noise_sigma * noise[i, b],
            keys,
            cell,
        )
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
            xyz[w, c] = (
                q0[c] * (1.0 - wb)
                + q1[c] * wb
                + (re0[c, 0] * (1.0 - wb) + re1[c, 0] * wb) * bx
                + (re0[c, 1] * (1.0 - wb) + re1[c, 1] * wb) * by
                + (re0[c, 2] * (1.0 - wb) + re1[c, 2] * wb) * bz
            )
        bt[w] = scan_t[i] + b * beam_dt
        beam[w] = b
        rng_out[w] = meas
        w += 1
    return w - at


@njit(cache=True, parallel=True, error_model="numpy")
def cast_scans(
    scan_t,
    beam_dirs,
    mount,
    beam_dt,
    tmax,
    noise_sigma,
    noise,
    t0,
    dt,
    pos_true,
    rpy_true,
    station,
    pos_est,
    rpy_est,
    cl,
    tile,
    stretches,
    items,
    bound,
    params,
    out_xyz,
    out_t,
    out_beam,
    out_range,
    counts,
    keys,
    cell,
):
    """Cast every beam of every scan; write hits (world xyz by the estimated pose) and return the
    number written. ``counts[i]`` gets the number of returns of scan i. ``keys`` (sorted, of
    :func:`corridor_keys` with side ``cell``) keeps only the returns that may lie in those cells
    (empty: every return).

    Scans are independent (each starts its centre-line search from the pose's station), so they are
    cast in parallel, each into its own rows of a scratch buffer (``beams`` rows per scan), then
    packed in scan order: the output is the same, bit for bit, on any number of threads.
    """
    nb = beam_dirs.shape[0]
    ns = scan_t.shape[0]
    rm = mount[:3, :3]
    tm = mount[:3, 3].copy()
    sweep = beam_dt * (nb - 1)
    # beam directions in base_link
    lb = np.empty((nb, 3))
    for b in range(nb):
        for c in range(3):
            lb[b, c] = (
                rm[c, 0] * beam_dirs[b, 0] + rm[c, 1] * beam_dirs[b, 1] + rm[c, 2] * beam_dirs[b, 2]
            )
    xyz = np.empty((ns * nb, 3))
    bt = np.empty(ns * nb)
    beam = np.empty(ns * nb, dtype=out_beam.dtype)
    rng_out = np.empty(ns * nb)
    for i in prange(ns):
        counts[i] = _cast_scan(
            i,
            scan_t,
            lb,
            tm,
            beam_dt,
            sweep,
            tmax,
            noise_sigma,
            noise,
            t0,
            dt,
            pos_true,
            rpy_true,
            station,
            pos_est,
            rpy_est,
            cl,
            tile,
            stretches,
            items,
            bound,
            params,
            xyz,
            bt,
            beam,
            rng_out,
            i * nb,
            keys,
            cell,
        )
    w = 0
    for i in range(ns):
        for j in range(i * nb, i * nb + counts[i]):
            for c in range(3):
                out_xyz[w, c] = xyz[j, c]
            out_t[w] = bt[j]
            out_beam[w] = beam[j]
            out_range[w] = rng_out[j]
            w += 1
    return w


# ---------------------------------------------------------------- driver


@njit(cache=True, error_model="numpy")
def _anticipate(want, ds, decel, accel):
    """Brake ahead of every slower stretch (backward pass), accelerate gently after (forward
    pass)."""
    v = want.copy()
    for i in range(v.shape[0] - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] * v[i + 1] + 2.0 * decel * ds))
    for i in range(1, v.shape[0]):
        v[i] = min(v[i], np.sqrt(v[i - 1] * v[i - 1] + 2.0 * accel * ds))
    return v
