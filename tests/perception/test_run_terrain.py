"""The terrain path of ``Perception`` on a small synthetic log: a car at 10 m/s down a straight
road, one laser scanning a line across it 12 m ahead, two rugged stretches that shake the IMU when
the rear axle rolls over them; the terrain part is learned from the log itself (its starting
parameters and threshold, no sweep: fast). The streamed roughness equals the batch classifier's on
the same events, a scan costs what its new points cost, the proactive command slows before the
first rugged stretch, NaN points are dropped and counted, a log without a pose or without the
laser runs the speed part and names what it skipped; outputs up to t do not change when the log
is cut at t (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from learn2drive.io import Drive, FrameStream, G, PointCloud, TimeSeries
from learn2drive.perception.bundle import write_parts
from learn2drive.perception.part import PartLearned
from learn2drive.perception.proactive import choose_for_bundle
from learn2drive.perception.run import Perception, RunSettings
from learn2drive.perception.speed import SpeedLearner, SpeedModel
from learn2drive.perception.terrain import TerrainLearner
from learn2drive.speed import HumanTrace, VelocityPlanner
from tests.perception.test_run import _bytes, cut_at

SPEED = 10.0  # m/s
SECONDS = 20.0  # of log
AHEAD = 12.0  # m from the rear axle to the laser's line
#: Rugged stretches of the road (x, m): one the terrain part learns from, one held out.
RUGGED = ((60.0, 80.0), (160.0, 175.0))
#: Every event scored above smooth road's scores slows (the threshold chosen on this log's held-out
#: stretch, nearly all rugged, lets fewer through: test_the_threshold_is_chosen_on_...).
SETTINGS = RunSettings(proactive_threshold=0.0)


def _height(x, y):
    """Flat road with a smooth swell; bumps 8 cm high on the rugged stretches."""
    z = 0.02 * np.sin(x / 7.0) + 0.005 * np.sin(3.0 * y)
    rough = np.zeros_like(x, dtype=bool)
    for lo, hi in RUGGED:
        rough |= (x >= lo) & (x <= hi)
    return z + np.where(rough, 0.08 * np.sin(9.0 * x) * np.cos(7.0 * y + x), 0.0)


def _drive(seconds: float = SECONDS, nan_scans: tuple[int, ...] = ()) -> Drive:
    rng = np.random.default_rng(5)
    t = np.arange(int(seconds * 100)) * 0.01
    x = SPEED * t
    z = G + 0.05 * rng.standard_normal(len(t))
    for lo, hi in RUGGED:  # the rear axle on a rugged stretch: shock at 15-30 Hz
        on = (x >= lo) & (x <= hi)
        z[on] += 6.0 * np.sin(2 * np.pi * 22 * t[on]) * rng.uniform(0.5, 1.0, on.sum())
    zeros = np.zeros_like(t)
    imu = TimeSeries(
        "imu", t, {"accel": np.column_stack([zeros, zeros, z]), "gyro": np.zeros((len(t), 3))}
    )
    pose = TimeSeries(
        "odometry",
        t,
        {
            "position": np.column_stack([x, zeros, zeros]),
            "rpy": np.zeros((len(t), 3)),
            "speed": np.full(len(t), SPEED),
        },
    )
    wheel = TimeSeries("speed", t, {"speed": np.full(len(t), SPEED)})
    limit = TimeSeries("series", t[::10], {"speed_limit": np.full(len(t[::10]), 15.0)})
    ts = np.arange(int(seconds * 75)) / 75.0
    y = np.arange(-2.0, 2.0, 0.1)
    scans = []
    for i, ti in enumerate(ts):
        xs = np.full(len(y), SPEED * ti + AHEAD)
        xyz = np.column_stack([xs, y, _height(xs, y)]).astype(np.float32)
        if i in nan_scans:
            xyz[::7, 2] = np.nan
        scans.append(PointCloud(xyz, np.full(len(y), ti)))
    laser = FrameStream.from_items("points", ts, scans, frame_id="odom")
    streams = {"imu": imu, "pose": pose, "wheel_speed": wheel, "speed_limit": limit}
    return Drive("straight-road", {**streams, "laser": laser}, meta={"track_m": 1.65})


@pytest.fixture(scope="module")
def drive():
    return _drive()


@pytest.fixture(scope="module")
def bundle(drive, tmp_path_factory):
    """Speed (the race's planner) and terrain (learned from ``drive``, its starting parameters), as
    ``learn`` writes them."""
    folder = tmp_path_factory.mktemp("bundle") / "both"
    folder.mkdir()
    planner = VelocityPlanner.from_thesis_units(0.25, 1.0)
    n = 50
    trace = HumanTrace(
        np.arange(n) * 0.1, np.arange(n) * 1.0, np.full(n, 10.0), np.zeros(n), np.full(n, 15.0)
    )
    speed = PartLearned({"alpha_g": 0.25}, {}, SpeedModel(planner, [trace], [True]))
    terrain = TerrainLearner(sweeps=0, restarts=1)
    learned = terrain.learn([drive])
    assert learned.metrics["test_positives"] > 0  # the held-out stretch is there to be found
    write_parts(
        folder,
        {"speed": (SpeedLearner(), speed), "terrain": (terrain, learned)},
        logs=[],
        skipped={},
        failed={},
        settings={"speed": {}},
    )
    return folder


@pytest.fixture(scope="module")
def streamed(bundle, drive):
    perception = Perception.load(bundle, SETTINGS)
    return perception, list(perception.run(drive))


def test_streamed_roughness_equals_the_batch_classifier_on_the_same_events(streamed):
    perception, out = streamed
    scans = [o.value for o in out if o.topic == "/perception/terrain/scan"]
    scored = [v for v in scans if v["events"] is not None]
    assert len(scans) == SECONDS * 75 and len(scored) > 100
    clf = perception.bundle.parts["terrain"].model.models["self-supervised"]
    batch = clf.decision_function(type(scored[0]["events"]).concat([v["events"] for v in scored]))
    assert np.array_equal(batch, np.concatenate([v["scores"] for v in scored]))
    # events sit at fixed route positions: the line 12 m ahead meets them one after the other, and
    # each is scored a few times as its patches fill, not on every scan that adds to it
    distances = np.concatenate([v["events"].distance for v in scored])
    assert all(len(v["events"].distance) == 1 for v in scored)
    assert np.all(np.diff(distances) >= 0)
    events, times = np.unique(distances, return_counts=True)
    assert np.array_equal(events, 1.5 * np.arange(8, 8 + len(events)))  # from 12 m on, every one
    last_x = SPEED * (SECONDS * 75 - 1) / 75 + AHEAD  # the last scan's line
    assert events[-1] == 1.5 * np.floor(last_x / 1.5) and times.max() <= 6
    # a scan's points on a wheel track carry their event's latest score, the others NaN
    latest = {}
    for v in scans:
        if v["events"] is not None:
            latest[float(v["events"].distance[0])] = v["scores"][0]
        on = np.isfinite(v["roughness"])
        if on.any():  # the scan's line lies in one event (either one, right on a boundary)
            x = float(v["xyz"][0, 0])
            near = {float(np.float32(v)) for d, v in latest.items() if d - 1e-6 <= x <= d + 1.5}
            assert len(set(v["roughness"][on].tolist())) == 1
            assert set(v["roughness"][on].tolist()) <= near and on.sum() < len(on)


def test_rugged_stretches_score_above_smooth_road(streamed):
    perception, out = streamed
    events = [
        (d, s)
        for o in out
        if o.topic == "/perception/terrain/scan" and o.value["events"] is not None
        for d, s in zip(o.value["events"].distance, o.value["scores"])
    ]
    last = dict(events)  # each event's final score
    d, s = np.array(list(last)), np.array(list(last.values()))
    rugged, touches = np.zeros(len(d), bool), np.zeros(len(d), bool)
    for lo, hi in RUGGED:  # the route's 0 m is x = 0
        rugged |= (d >= lo) & (d + 1.5 <= hi)
        touches |= (d + 1.5 > lo) & (d < hi)
    assert rugged.sum() > 15 and (~touches).sum() > 80
    assert s[rugged].min() > s[~touches].max()


def test_proactive_command_slows_before_the_first_rugged_stretch(streamed, drive):
    _, out = streamed
    t = np.array([o.t for o in out if o.topic == "/perception/speed/reactive"])
    reactive = np.array([o.value for o in out if o.topic == "/perception/speed/reactive"])
    proactive = np.array([o.value for o in out if o.topic == "/perception/speed/proactive"])
    assert (proactive <= 15.0).all()  # never above the limit
    x = SPEED * t  # where the rear axle is
    before = (x > RUGGED[0][0] - 10.0) & (x < RUGGED[0][0])  # the last 10 m before it
    assert (proactive[before] < reactive[before] - 0.5).all()
    far = x < RUGGED[0][0] - AHEAD - 5.0  # no rugged patch in sight yet
    assert np.array_equal(proactive[far], reactive[far])


def test_the_threshold_is_chosen_on_the_bundles_held_out_events(bundle, drive):
    perception = Perception.load(bundle)
    perception.bind(drive)
    chosen = perception.operating
    assert chosen.name == "threshold" and chosen.table and not chosen.note
    again = choose_for_bundle(perception.bundle)  # the bundle alone decides
    assert (chosen.value, chosen.gain) == (again.value, again.gain)
    within = [r for r in chosen.table if r["time_change_pct"] <= chosen.budget_pct]
    best = min(r["L4_change_pct"] for r in within)
    mine = [r for r in within if (r["threshold"], r["gain"]) == (chosen.value, chosen.gain)]
    assert mine and mine[0]["L4_change_pct"] == best
    assert chosen.gain > 1.0  # the held-out stretch is rugged: slowing fully costs too much
    perception.bind(_drive(3.0))  # another log: the choice stays
    assert perception.operating is chosen


@pytest.mark.slow
def test_outputs_up_to_t_do_not_change_when_the_laser_log_is_cut_at_t(bundle, drive, streamed):
    _, full = streamed
    for cut in (6.66,):  # the proactive command is slowing by then
        part = list(Perception.load(bundle, SETTINGS).run(cut_at(drive, cut)))
        assert _bytes(part) == _bytes([o for o in full if o.t <= cut]), cut


def test_nan_points_are_dropped_and_counted(bundle):
    perception = Perception.load(bundle)
    out = list(perception.run(_drive(3.0, nan_scans=(10, 11))))
    assert perception.summary()["nan_points_dropped"] == 2 * len(range(0, 40, 7))
    scans = [o.value for o in out if o.topic == "/perception/terrain/scan"]
    assert len(scans) == 3 * 75 and all(np.isfinite(v["xyz"]).all() for v in scans)
    last = [o for o in out if o.topic == "/diagnostics"][-1].value["status"]
    points = next(s for s in last if s["name"].endswith("laser points"))
    assert points["values"]["dropped"] == str(2 * len(range(0, 40, 7)))


@pytest.mark.parametrize("stream, says", [("pose", "no pose"), ("laser", "no laser stream")])
def test_a_log_without_a_stream_of_terrain_runs_the_speed_part_and_names_what_it_skipped(
    bundle, stream, says
):
    drive = _drive(3.0)
    del drive.streams[stream]
    perception = Perception.load(bundle)
    out = list(perception.run(drive))
    assert set(perception.skipped) == {"terrain", "proactive", "camera"}  # no camera part
    assert says in perception.skipped["terrain"]
    assert {o.topic for o in out} == {
        "/perception/shock",
        "/perception/speed/reactive",
        "/diagnostics",
    }
    diag = [s["message"] for o in out if o.topic == "/diagnostics" for s in o.value["status"]]
    assert any(f"skipped: {says}" in m for m in diag)
