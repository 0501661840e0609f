"""IMU, pose estimate and lasers of the simulator."""

import dataclasses

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt, welch

from learn2drive.errors import ParameterError
from learn2drive.io import G
from learn2drive.sim import ROUTES, LaserConfig, PoseErrorConfig, laser_set, simulate

BAND = butter(2, [0.3, 12.0], "bandpass", fs=100.0, output="sos")


@pytest.fixture(scope="module")
def mountain():
    return simulate("mountain", 0.3, 5, lasers=0)


@pytest.fixture(scope="module")
def flat_exact():
    return simulate("flat", 0.05, 2, pose_error=PoseErrorConfig.none())


def test_gravity_in_raw_z_and_gone_after_band_pass(mountain):
    """Raw z carries +1 G (projected through pitch); the 0.3-12 Hz band removes it and the driveline
    vibration, leaving the true shock (thesis 2.4.1, fig. 2.2)."""
    az = mountain["imu"]["accel"][:, 2]
    truth = mountain.meta["truth"]
    pitch, roll = truth.rpy[:, 1], truth.rpy[:, 0]
    assert az.mean() == pytest.approx(G * np.mean(np.cos(pitch) * np.cos(roll)), abs=0.1)
    assert az[:50].mean() == pytest.approx(G, abs=0.2)  # at rest before moving off
    band = sosfiltfilt(BAND, az)
    assert abs(band.mean()) < 0.01
    assert abs(band.mean()) < 1e-3 * az.mean()
    true_band = sosfiltfilt(BAND, truth.body_accel_z)
    assert np.corrcoef(band, true_band)[0, 1] > 0.95
    # the driveline vibration lives above 12 Hz: plenty of power there in the raw signal, little
    # after
    f, p_raw = welch(az - az.mean(), fs=100.0, nperseg=1024)
    _, p_band = welch(band, fs=100.0, nperseg=1024)
    hi = f > 15.0
    assert p_band[hi].sum() < 0.2 * p_raw[hi].sum()


def test_specific_force_is_acceleration_minus_gravity_in_the_body_frame(mountain):
    """The true IMU reading against an independent computation: world acceleration from finite
    differences of the true velocity, plus gravity, rotated into the body by the true attitude."""
    truth = mountain.meta["truth"]
    acc = np.zeros_like(truth.velocity)
    acc[1:] = (
        np.diff(truth.velocity, axis=0) / np.diff(truth.t)[:, None]
    )  # the IMU sees the last step's change
    acc[:, 2] = truth.body_accel_z  # the heave acceleration is exact in the truth
    f_world = acc + [0.0, 0.0, G]
    r, p, y = truth.rpy.T
    # R(rpy)^T f, ZYX
    hx = np.cos(y) * f_world[:, 0] + np.sin(y) * f_world[:, 1]
    bx = np.cos(p) * hx - np.sin(p) * f_world[:, 2]
    moving = truth.speed > 1.0
    err = (bx - truth.specific_force[:, 0])[moving]
    assert np.sqrt(np.mean(err**2)) < 0.05
    # and on the grades the projection of gravity is what dominates the x axis
    assert np.ptp(G * np.sin(p[moving])) > 0.5


def test_imu_noise_and_bias_are_present(mountain):
    truth = mountain.meta["truth"]
    err = mountain["imu"]["accel"][:, 2] - truth.specific_force[:, 2]
    assert 0.05 < err.std() < 1.0
    gerr = mountain["imu"]["gyro"] - truth.angular_rate
    assert np.all(gerr.std(axis=0) > 0.001)


def test_flat_ground_without_pose_error_is_at_zero(flat_exact):
    laser = flat_exact["laser"]
    z = np.concatenate([c.xyz[:, 2] for c in laser])
    assert len(z) == len(laser) * 181  # every beam returns on flat ground
    assert np.abs(z).max() < 0.01  # range noise 1 cm along a ray 6 degrees below level


def test_laser_geometry(flat_exact):
    laser = flat_exact["laser"]
    cfg = LaserConfig()
    assert laser.rate == pytest.approx(75.0, rel=1e-6)
    scan = laser[len(laser) // 2]
    assert scan.xyz.dtype == np.float32 and scan.t.dtype == np.float64
    assert np.array_equal(scan.fields["beam"], np.arange(181))
    centre = scan.fields["range"][90]
    assert centre == pytest.approx(cfg.mount_m[2] / np.sin(np.radians(cfg.tilt_deg)), abs=0.05)
    # per-point times spread over the sweep, inside the scan period
    assert np.all(np.diff(scan.t) > 0) and scan.t[-1] - scan.t[0] < 1 / 75
    # the scan line crosses the road 90 degrees wide: its ends are as far to the side as ahead
    pose = flat_exact["pose"].at([scan.t[90]])
    ahead = scan.xyz[:, 0] - pose["position"][0, 0] - cfg.mount_m[0]  # from the laser
    side = scan.xyz[:, 1] - pose["position"][0, 1]
    assert side[0] == pytest.approx(-ahead[0], rel=0.02) and side[-1] == pytest.approx(
        ahead[-1], rel=0.02
    )


def test_laser_sees_the_true_height_field_on_rough_ground():
    """Without pose error every point lies on the true ground (ray casting through the features)."""
    route = dataclasses.replace(ROUTES["rough"], zones_per_mile=40.0)
    drive = simulate(route, 0.05, 3, pose_error=PoseErrorConfig.none())
    assert drive.meta["route"]["stretches"]
    truth = drive.meta["truth"]
    laser = drive["laser"]
    pts = np.concatenate([laser[i].xyz for i in range(0, len(laser), 5)]).astype(np.float64)
    ground = truth.height(pts[:, 0], pts[:, 1])
    err = pts[:, 2] - ground
    assert np.percentile(np.abs(err), 99) < 0.01
    # the rough stretches are visible: more height variation on them than off them
    sd = truth.route.to_sd(pts[:, 0], pts[:, 1])
    on_road = np.abs(sd[:, 1]) < truth.route.config.road_half_width_m
    kinds = truth.route.labels(sd[:, 0], sd[:, 1])
    relief = ground - truth.route.elevation(sd[:, 0])
    bumpy = lambda sel: np.mean(np.abs(relief[sel]) > 0.02)  # noqa: E731
    assert bumpy(on_road & (kinds > 0)) > 10 * bumpy(on_road & (kinds == 0))


def test_z_error_between_scans_grows_with_time_between_them():
    """Thesis fig. 3.3: on flat ground the z difference of two scans grows with the time between
    them, because the pose error is a random walk; with a perfect pose it stays at the noise."""
    drive = simulate("flat", 0.3, 4)
    med = np.array([np.median(c.xyz[:, 2]) for c in drive["laser"]])
    diff = [
        np.mean(np.abs(med[int(lag * 75) :] - med[: -int(lag * 75)])) for lag in (0.1, 1.0, 3.0)
    ]
    assert diff[0] < diff[1] < diff[2]
    assert diff[2] > 3 * diff[0]
    assert diff[2] > 0.02  # centimetres, as in the thesis


def test_several_lasers_at_different_tilts():
    drive = simulate("flat", 0.03, 1, lasers=3, pose_error=PoseErrorConfig.none())
    names = [n for n in drive.streams if n.startswith("laser")]
    assert names == ["laser_0", "laser_1", "laser_2"]
    centre = [np.median([c.fields["range"][90] for c in drive[n]]) for n in names]
    assert centre[0] > centre[1] > centre[2]  # steeper tilt, nearer line
    assert set(drive.transforms) >= {"imu", *names}


def test_laser_resolution_spans_the_same_view_with_fewer_beams():
    """1 degree between beams: 91 beams over the same 90 degrees, every other beam of the 0.5-degree
    laser, so half the points on the same ground; the default set is unchanged."""
    fine, coarse = laser_set(2), laser_set(2, 1.0)
    assert [las.beams for las in fine] == [181, 181] and [las.beams for las in coarse] == [91, 91]
    assert fine == laser_set(2, 0.5) and fine[0] == dataclasses.replace(
        LaserConfig(), mount_m=fine[0].mount_m
    )
    np.testing.assert_allclose(coarse[0].directions(), fine[0].directions()[::2])
    drives = [
        simulate("flat", 0.02, 1, lasers=lasers, pose_error=PoseErrorConfig.none())
        for lasers in (fine, coarse)
    ]
    counts = [sum(len(c.xyz) for c in drive["laser_0"]) for drive in drives]
    assert counts[1] / counts[0] == pytest.approx(91 / 181, rel=0.02)
    for bad in (0.0, -1.0, 0.7):
        with pytest.raises(ParameterError, match="resolution"):
            laser_set(2, bad)


def test_wheel_speed_tracks_true_speed(mountain):
    truth = mountain.meta["truth"]
    ws = mountain["wheel_speed"]["speed"]
    assert np.abs(ws - truth.speed).mean() < 0.1
    assert np.all(ws >= 0)


def test_estimated_pose_error_is_a_bounded_random_walk():
    drive = simulate("flat", 0.3, 7, lasers=0)
    err = drive.meta["truth"].pose_error_rpy[:, 1]
    assert np.degrees(np.abs(err).max()) < 2.0
    # a random walk: over lags well below the 30 s correlation time the variance of the change grows
    # in proportion to the lag
    var = {lag: np.var(err[lag:] - err[:-lag]) for lag in (10, 100)}
    assert 5.0 < var[100] / var[10] < 15.0
    assert np.allclose(drive["pose"]["rpy"][:, 1] - drive.meta["truth"].rpy[:, 1], err)


# three lasers over 0.15 mi (slow); the default run keeps test_z_error_between_scans_grows_...
@pytest.mark.slow
def test_same_patch_seen_by_several_lasers_disagrees_more_the_later():
    """Fig. 3.3 as the thesis measured it: pairs of points in the same 0.5 m cell of flat ground,
    seen by lasers at different tilts, differ in z more the longer the time between their scans."""
    drive = simulate("flat", 0.15, 4, lasers=3)
    pts = np.concatenate(
        [
            np.column_stack([c.xyz.astype(np.float64), c.t])
            for name in ("laser_0", "laser_1", "laser_2")
            for c in drive[name]
        ]
    )
    cell = np.floor(pts[:, :2] / 0.5).astype(np.int64)
    key = cell[:, 0] * 1_000_003 + cell[:, 1]
    order = np.argsort(key, kind="stable")
    pts, key = pts[order], key[order]
    # pairs of points up to 24 places apart in the sorted order, when they share a cell
    pairs = [(np.arange(len(key) - k), np.arange(k, len(key))) for k in range(1, 25)]
    i = np.concatenate([a[key[a] == key[b]] for a, b in pairs])
    j = np.concatenate([b[key[a] == key[b]] for a, b in pairs])
    dt, dz = np.abs(pts[i, 3] - pts[j, 3]), np.abs(pts[i, 2] - pts[j, 2])
    edges = [0.005, 0.05, 0.3, 0.5, 0.7]
    means = [dz[(dt >= lo) & (dt < hi)].mean() for lo, hi in zip(edges[:-1], edges[1:])]
    assert all(m1 < m2 for m1, m2 in zip(means, means[1:]))
    assert means[-1] > 4 * means[0]
