"""``run`` on a simulated desert drive (IMU, pose, wheel speed, limits, two lasers) with a bundle
``learn`` made on it: the streamed roughness equals the batch classifier's, outputs up to t do not
change when the log is cut at t, the proactive command slows before the first patch it predicts
rugged, the annotated MCAP reads back with learn2drive's reader and with the ``mcap`` library's,
and a log without its lasers still runs the speed part. Simulating and learning take minutes: every
test here is slow."""

from __future__ import annotations

import datetime

import numpy as np
import pytest

from learn2drive.io import open_drive
from learn2drive.io.mcap_writer import write_mcap
from learn2drive.perception.run import TOPICS, Perception, RunSettings
from learn2drive.sim import laser_set, simulate
from learn2drive.terrain import TerrainDataset
from tests.badinput.harness import run
from tests.perception.test_run import _bytes, cut_at

pytestmark = pytest.mark.slow

#: The drive tests/perception/test_sim_logs.py learns both parts from; two lasers at 1 degree.
MILES, SEED = 1.2, 11
#: Runs stream the first CUT seconds only (a laser scan costs ~15 ms on a loaded machine).
CUT = 40.0
START = "2026-06-01T12:00:00Z"


@pytest.fixture(scope="session")
def sim(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run-sim")
    drive = simulate("desert", MILES, SEED, lasers=laser_set(2, 1.0))
    log = write_mcap(drive, folder / "drive.mcap")
    bundle = folder / "bundle"
    argv = ["learn", str(log), "--out", str(bundle), "--restarts", "1", "--sweeps", "2"]
    outcome = run([*argv, "--parts", "speed", "terrain"])
    assert outcome.code == 0, outcome.describe()
    drive = open_drive(log)
    short = write_mcap(cut_at(drive, CUT), folder / "short.mcap")
    return {"log": log, "short": short, "bundle": bundle, "drive": drive}


@pytest.fixture(scope="session")
def streamed(sim):
    perception = Perception.load(sim["bundle"])
    return perception, list(perception.run(cut_at(sim["drive"], CUT)))


def test_streamed_roughness_equals_the_batch_classifier(streamed):
    perception, out = streamed
    assert set(perception.bundle.parts) == {"speed", "terrain"}
    scans = [o for o in out if o.topic == "/perception/terrain/scan"]
    scored = [o.value for o in scans if o.value["events"] is not None]
    assert len(scored) > 100 and len(scans) > 1000
    batch = TerrainDataset.concat([v["events"] for v in scored])
    clf = perception.bundle.parts["terrain"].model.models["self-supervised"]
    streamed = np.concatenate([v["scores"] for v in scored])
    assert np.array_equal(clf.decision_function(batch), streamed)
    # every scored point of a scan carries its event's score
    rough = np.concatenate([v["roughness"] for v in scored])
    assert np.isfinite(rough).any() and set(np.unique(rough[np.isfinite(rough)])) <= set(
        streamed.astype(np.float32)
    )


def test_outputs_up_to_t_are_the_same_when_the_sim_log_is_cut_at_t(sim, streamed):
    _, full = streamed
    camera = {"/perception/camera/detections", "/perception/camera/boxes"}  # no camera simulated
    assert {o.topic for o in full} == set(TOPICS) - camera
    for cut in (12.345, 25.0):
        part = list(Perception.load(sim["bundle"]).run(cut_at(sim["drive"], cut)))
        assert _bytes(part) == _bytes([o for o in full if o.t <= cut]), cut


def test_proactive_never_exceeds_the_limit(sim, streamed):
    _, out = streamed
    reactive = np.array([o.value for o in out if o.topic == "/perception/speed/reactive"])
    proactive = np.array([o.value for o in out if o.topic == "/perception/speed/proactive"])
    assert len(reactive) == len(proactive) == len(cut_at(sim["drive"], CUT)["imu"])
    limit = np.asarray(cut_at(sim["drive"], CUT)["speed_limit"]["speed_limit"])
    assert np.isfinite(proactive).all() and (proactive <= limit.max()).all()


def test_proactive_command_slows_before_the_first_patch_predicted_rugged(sim):
    """The route's first rugged stretch starts 153 m in (seed 11); the terrain part sees it ahead.
    The planner is the race's (0.25 G, 1 mph/s, thesis 3.8.2) and every event scoring 0 or more
    may slow it: the proactive command leaves the limit only after the stream has scored such an
    event, and while the car is still short of it."""
    from learn2drive.speed import VelocityPlanner

    drive = sim["drive"]
    first = drive.meta["route"]["stretches"][0]["start_m"]
    pose = drive["pose"]
    reach = float(pose.t[np.searchsorted(pose["distance"], first)])
    perception = Perception.load(sim["bundle"], RunSettings(proactive_threshold=0.0))
    perception.bundle.parts["speed"].model.planner = VelocityPlanner.from_thesis_units(0.25, 1.0)
    out = list(perception.run(cut_at(drive, reach + 5.0)))
    flagged = [
        (o.t, d)
        for o in out
        if o.topic == "/perception/terrain/scan" and o.value["events"] is not None
        for d, v in zip(o.value["events"].distance, o.value["scores"])
        if v >= 0.0
    ]
    t = np.array([o.t for o in out if o.topic == "/perception/speed/proactive"])
    proactive = np.array([o.value for o in out if o.topic == "/perception/speed/proactive"])
    limits = drive["speed_limit"]
    limit = np.interp(t, limits.t, np.asarray(limits["speed_limit"]))
    slow = np.flatnonzero(proactive < limit - 1e-9)
    assert len(slow) > 10 and flagged
    # where the rear axle is: distance along the odometry path at the latest pose, as the stream
    xy = np.asarray(pose["position"])[:, :2]
    path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    route = path[np.searchsorted(pose.t, t, side="right") - 1]
    t0 = t[slow[0]]
    seen = [d for ts, d in flagged if ts <= t0]
    assert seen and route[slow[0]] < max(seen)  # slowing for an event it has seen, still ahead


def test_annotated_mcap_reads_back_with_both_readers(sim, tmp_path):
    make_reader = pytest.importorskip("mcap.reader").make_reader

    out = tmp_path / "annotated.mcap"
    outcome = run(
        ["run", str(sim["bundle"]), str(sim["short"]), "--output", str(out), "--start-time", START]
    )
    assert outcome.code == 0, outcome.describe()
    assert "x real time" in outcome.stderr and "/perception/terrain/grid" in outcome.stdout
    start_ns = (
        int(datetime.datetime.fromisoformat(START.replace("Z", "+00:00")).timestamp()) * 10**9
    )
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schemas == TOPICS
        stats = summary.statistics
        assert stats.message_start_time >= start_ns
        counts = {summary.channels[k].topic: v for k, v in stats.channel_message_counts.items()}
    short = cut_at(sim["drive"], CUT)
    assert counts["/perception/shock"] == counts["/perception/speed/reactive"] == len(short["imu"])
    assert counts["/perception/terrain/scan"] == sum(len(short[n]) for n in ("laser_0", "laser_1"))
    # the two lasers scan at the same instants: their clouds share stamps on the one scan topic,
    # which learn2drive's reader keeps (and notes) only when asked to
    drive = open_drive(out, time_policy="keep")
    points = [s for s in drive.streams.values() if getattr(s, "kind", "") == "points"]
    assert len(points) == 1 and len(points[0]) == counts["/perception/terrain/scan"]
    cloud = points[0][len(points[0]) // 2]
    assert "roughness" in cloud.fields and np.asarray(cloud.xyz).shape[1] == 3
    assert float(points[0].t[0]) >= start_ns / 1e9
    skipped = drive.meta.get("skipped_topics", {})
    assert {"/perception/terrain/grid", "/diagnostics"} <= set(skipped)


def test_a_log_without_its_lasers_runs_the_speed_part_and_says_so(sim):
    drive = cut_at(sim["drive"], 10.0)
    for name in ("laser_0", "laser_1"):
        del drive.streams[name]
    perception = Perception.load(sim["bundle"])
    out = list(perception.run(drive))
    assert set(perception.skipped) == {"terrain", "proactive", "camera"}
    assert "no laser stream" in perception.skipped["terrain"]
    assert {o.topic for o in out} == {
        "/perception/shock",
        "/perception/speed/reactive",
        "/diagnostics",
    }
