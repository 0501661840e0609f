"""The terrain preparation's shortcuts give bit for bit what the plain path gives (issue 24): the
labeller's grid pre-filter against querying every laser point, the simulator's lasers cast only
near the wheels' paths against casting every beam, and the fit's kept point penalties against
computing them for every candidate."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_straight_drive
from scipy.spatial import cKDTree

from learn2drive.terrain import RoughnessClassifier, TerrainDataset, _kernel
from learn2drive.terrain import labelling as lab

FIELDS = ("points", "offsets", "laser", "t", "shock", "speed", "ruggedness", "distance", "position")


def assert_same_dataset(a: TerrainDataset, b: TerrainDataset) -> None:
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        assert np.array_equal(x, y, equal_nan=True), f
    assert a.skipped == b.skipped and a.meta == b.meta


@pytest.fixture
def query_everything(monkeypatch):
    """The labeller as before the pre-filter: every laser point goes to the k-d tree queries."""

    def label(drive, config):
        with monkeypatch.context() as m:
            m.setattr(lab._Tracks, "maybe_near", lambda self, xy: np.ones(len(xy), bool))
            return lab.label_drive(drive, config)

    return label


def test_prefilter_keeps_every_point_within_the_radius_of_a_track():
    rng = np.random.default_rng(3)
    radius = 0.1
    # a curving track far from the origin (UTM-sized), sampled every 5 cm
    s = np.arange(0.0, 200.0, 0.05)
    track = np.column_stack([4.5e5 + s, 5.2e6 + 20.0 * np.sin(s / 30.0)])
    grid = np.zeros(len(s), np.int64)
    tracks = lab._wheel_tracks(*_pose_of(track), 0.8, grid, radius)
    samples = tracks.xy.reshape(-1, 2)
    # points at up to 1.5 radius from random samples in every direction, half of them right at
    # the radius, and some a radius away along x or y (the worst case for the grid's cells)
    k = rng.integers(0, len(samples), 20000)
    r = radius * np.r_[rng.uniform(0, 1.5, 10000), np.ones(10000)]
    angle = rng.uniform(0, 2 * np.pi, len(k))
    angle[:4000] = 0.5 * np.pi * rng.integers(0, 4, 4000)
    xy = samples[k] + np.column_stack([r * np.cos(angle), r * np.sin(angle)])
    d, _ = cKDTree(samples).query(xy, distance_upper_bound=radius)
    maybe = tracks.maybe_near(xy)
    assert maybe[np.isfinite(d)].all()
    assert 10000 < np.isfinite(d).sum() < len(d)  # both kinds were drawn
    # and far from the tracks, little passes: the queries shrink
    far = samples[k] + rng.uniform(-10, 10, (len(k), 2))
    assert tracks.maybe_near(far).mean() < 0.2


def _pose_of(xy):
    """(times, a pose stream) of a car whose rear axle follows ``xy`` at 10 m/s."""
    from learn2drive.io import TimeSeries

    step = np.hypot(*np.diff(xy, axis=0).T)
    t = np.r_[0.0, np.cumsum(step)] / 10.0
    yaw = np.unwrap(np.r_[np.arctan2(*np.diff(xy, axis=0).T[::-1]), 0.0])
    yaw[-1] = yaw[-2]
    rpy = np.column_stack([np.zeros_like(t), np.zeros_like(t), yaw])
    position = np.column_stack([xy, np.zeros_like(t)])
    return t, TimeSeries("odometry", t, {"position": position, "rpy": rpy})


def test_labelling_the_straight_drive_is_unchanged(query_everything):
    drive = make_straight_drive()
    assert_same_dataset(lab.label_drive(drive), query_everything(drive, lab.THESIS_LABELS))


def test_labelling_a_simulated_stretch_is_unchanged(query_everything, monkeypatch):
    """Curves, lasers at 1 degree, pose error: the route and lasers of the report's terrain part;
    most points never reach the k-d trees."""
    from learn2drive.sim import laser_set, simulate

    calls = []
    real = lab._Tracks.maybe_near

    def spy(self, xy):
        out = real(self, xy)
        calls.append((len(xy), int(out.sum())))
        return out

    monkeypatch.setattr(lab._Tracks, "maybe_near", spy)
    drive = simulate(route="desert", miles=0.02, seed=11, lasers=laser_set(2, 1.0))
    config = lab.LabelConfig(radius=0.10, track=drive.meta["config"].vehicle.track_m)
    new = lab.label_drive(drive, config)
    seen, kept = np.sum(calls, axis=0)
    assert len(new) > 10 and kept < 0.5 * seen
    assert_same_dataset(new, query_everything(drive, config))


def test_fit_with_kept_penalties_matches_computing_each(monkeypatch):
    """The fit keeps the point penalties (a7..a10) of the last two settings; the old fit computed
    them for every candidate. Same theta, mu, objective and history, far fewer kernel calls."""
    rng = np.random.default_rng(0)
    left, right, rug = [], [], []
    for e in range(40):
        for side in (left, right):
            p = np.column_stack(
                [
                    rng.uniform(0, 1.5, 12),
                    rng.uniform(-0.1, 0.1, 12),
                    rng.normal(0, 0.02 + 0.03 * (e % 7 == 0), 12),
                    rng.uniform(0, 2, 12),
                    rng.normal(0, 0.2, 12),
                    rng.normal(0, 0.2, 12),
                ]
            )
            side.append(p)
        rug.append(1.0 if e % 7 == 0 else 0.001 * e)
    data = TerrainDataset.from_patches(left, right, rug)
    calls = []
    real = _kernel.point_penalty

    def counted(points, a):
        calls.append(1)
        return real(points, a)

    monkeypatch.setattr(_kernel, "point_penalty", counted)
    new = RoughnessClassifier(n_sweeps=2, random_state=2).fit(data)
    n_new = len(calls)
    calls.clear()
    monkeypatch.setattr(_kernel.PairTerms, "penalty", lambda self, a: counted(self.points, a))
    old = RoughnessClassifier(n_sweeps=2, random_state=2).fit(data)
    assert np.array_equal(new.theta_, old.theta_)
    assert np.array_equal(new.history_, old.history_)
    assert (new.mu_, new.objective_) == (old.mu_, old.objective_)
    assert n_new < 0.5 * len(calls)


def _car_on_a_curve(speed=30.0, n=3000):
    """(estimated position, estimated rpy) at 100 Hz of a car on an S-curve far from the origin,
    at ``speed`` m/s (0.3 m between pose samples), with a wobbling yaw estimate."""
    s = speed * 0.01 * np.arange(n)
    xy = np.column_stack([6.1e5 + s, 4.1e6 + 40.0 * np.sin(s / 60.0)])
    yaw = np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0])) + 0.01 * np.sin(s)
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    pos = np.column_stack([xy, np.zeros(n)])
    return pos, np.column_stack([np.zeros(n), np.zeros(n), yaw])


def test_wheel_corridor_holds_every_point_the_labeller_can_match():
    """Points and beam segments within the labeller's radius of its wheel tracks (5 cm samples of
    the interpolated pose) lie in the corridor's cells; most points a few metres off do not."""
    from learn2drive.io import TimeSeries
    from learn2drive.sim import kernels as kn
    from learn2drive.sim.simulate import wheel_corridor

    rng = np.random.default_rng(4)
    radius, half = 0.1, 0.825
    pos, rpy = _car_on_a_curve()
    t = 0.01 * np.arange(len(pos))
    keys, cell = wheel_corridor(pos, rpy, half, radius)
    pose = TimeSeries("odometry", t, {"position": pos, "rpy": rpy})
    grid_t = np.linspace(t[0], t[-1], 17000)  # ~5 cm apart, as the labeller's distance grid
    samples = lab._wheel_tracks(grid_t, pose, half, np.zeros(len(grid_t), np.int64), radius)
    samples = samples.xy.reshape(-1, 2)
    k = rng.integers(0, len(samples), 20000)
    r = radius * np.r_[rng.uniform(0, 1, 10000), np.ones(10000)]
    angle = rng.uniform(0, 2 * np.pi, len(k))
    angle[:4000] = 0.5 * np.pi * rng.integers(0, 4, 4000)
    xy = samples[k] + np.column_stack([r * np.cos(angle), r * np.sin(angle)])
    none = np.zeros(2)
    assert all(kn._may_be_near(p, none, 0.0, 0.0, keys, cell) for p in xy)
    # a segment through such a point, as a beam's possible hits: found wherever the point lies on it
    b = rng.normal(size=(len(xy), 2))
    b /= np.hypot(*b.T)[:, None]
    before, after = rng.uniform(0, 3, (2, len(xy)))
    assert all(
        kn._may_be_near(p - m0 * d, d, 0.0, m0 + m1, keys, cell)
        for p, d, m0, m1 in zip(xy, b, before, after)
    )
    far = samples[k] + rng.uniform(-10, 10, (len(k), 2))
    assert np.mean([kn._may_be_near(p, none, 0.0, 0.0, keys, cell) for p in far]) < 0.2


def test_lasers_near_wheels_give_the_same_dataset():
    """The report's lasers at 1 degree on rocks (desert seed 72): casting only the beams that may
    land near a wheel's path labels the same dataset bit for bit (but for the count of points the
    labeller was given), from a tenth of the points; each of them is a point of the full cast."""
    from learn2drive.sim import laser_set, simulate

    def run(near):
        drive = simulate(
            route="desert", miles=0.03, seed=72, lasers=laser_set(2, 1.0), lasers_near_wheels=near
        )
        config = lab.LabelConfig(radius=0.10, track=drive.meta["config"].vehicle.track_m)
        return drive, lab.label_drive(drive, config)

    full_drive, full = run(None)
    near_drive, near = run(0.10)
    assert full.ruggedness.max() > 0.1  # rough events: the beams near the wheels were marched
    a, b = dict(full.meta), dict(near.meta)
    assert b.pop("points_seen") < 0.2 * a.pop("points_seen")
    full.meta, near.meta = a, b
    assert_same_dataset(full, near)
    for name, stream in near_drive.streams.items():
        if stream.kind != "points":
            continue
        kept, every = stream.loader, full_drive.streams[name].loader

        def rows(x):
            return {
                (r.tobytes(), t, int(beam), q)
                for r, t, beam, q in zip(x.xyz, x.t, x.beam, x.range.tolist())
            }

        assert stream.meta["near_wheels_m"] == 0.10
        assert rows(kept) <= rows(every)
