"""``Perception`` on a small synthetic log (IMU 100 Hz, wheel speed, speed limits; no laser) with a
speed-only bundle made in the test: causality, agreement with the offline planner, the terrain
part skipped by name, NaN messages skipped and counted, a newer bundle refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from learn2drive.errors import DataFormatError, MissingStreamError
from learn2drive.io import Drive, G, TimeSeries
from learn2drive.perception.annotate import Messages
from learn2drive.perception.bundle import MANIFEST
from learn2drive.perception.run import Perception, causal_shock
from learn2drive.speed import VelocityPlanner
from tests.badinput.harness import assert_refused, run
from tests.perception.bundles import speed_only_bundle


def _drive(seconds: float = 30.0, seed: int = 3, nan_at: tuple[int, ...] = ()) -> Drive:
    """A car at 12 m/s over bumps: IMU z with bursts of shock, wheel speed, a limit of 15 m/s that
    drops to 11 m/s halfway."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 100)) * 0.01
    z = G + 0.05 * rng.standard_normal(len(t))
    for start in rng.uniform(2, seconds - 1, 6):
        burst = (t > start) & (t < start + 0.3)
        z[burst] += 4.0 * np.sin(2 * np.pi * 6 * (t[burst] - start))
    accel = np.column_stack([np.zeros_like(t), np.zeros_like(t), z])
    accel[list(nan_at), 2] = np.nan
    speed = 12.0 + 0.5 * np.sin(t / 3)
    limit = np.where(t < seconds / 2, 15.0, 11.0)
    imu = TimeSeries("imu", t, {"accel": accel, "gyro": np.zeros((len(t), 3))})
    wheel = TimeSeries("speed", t[::2], {"speed": speed[::2]})
    lim = TimeSeries("series", t[::10], {"speed_limit": limit[::10]})
    return Drive("synthetic", {"imu": imu, "wheel_speed": wheel, "speed_limit": lim})


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """A speed-only bundle (the race's planner) written as ``learn`` writes one."""
    folder = tmp_path_factory.mktemp("bundle") / "speed-only"
    return speed_only_bundle(folder, 0.25, 1.0)


def cut_at(drive: Drive, t: float) -> Drive:
    """``drive`` with only the messages at or before ``t`` (``slice`` ends before its end)."""
    return drive.slice(None, float(np.nextafter(t, np.inf)))


def _bytes(outputs) -> list[tuple[str, bytes]]:
    """Each output's topic and CDR bytes, diagnostics without the latency (wall clock)."""
    msgs = Messages()
    rows = []
    for o in outputs:
        if o.topic == "/diagnostics":
            for s in o.value["status"]:
                s["values"] = {k: v for k, v in s.get("values", {}).items() if "latency" not in k}
        rows.append((o.topic, msgs.serialize(o, int(round(o.t * 1e9)))))
    return rows


def test_outputs_up_to_t_do_not_change_when_the_log_is_cut_at_t(bundle):
    drive = _drive(12.0)
    full = list(Perception.load(bundle).run(drive))
    assert {o.topic for o in full} >= {"/perception/shock", "/perception/speed/reactive"}
    for cut in (0.05, 3.3, 7.0):
        part = list(Perception.load(bundle).run(cut_at(drive, cut)))
        expected = [o for o in full if o.t <= cut]
        assert _bytes(part) == _bytes(expected), cut
        assert all(o.t <= cut for o in part)


def test_streamed_speed_commands_equal_the_offline_plan_sample_for_sample(bundle):
    drive = _drive()
    perception = Perception.load(bundle)
    out = list(perception.run(drive))
    streamed = np.array([o.value for o in out if o.topic == "/perception/speed/reactive"])
    shock_streamed = np.array([o.value for o in out if o.topic == "/perception/shock"])
    imu, wheel, lim = drive["imu"], drive["wheel_speed"], drive["speed_limit"]
    shock = causal_shock(imu.t, imu["accel"][:, 2], "thesis")
    assert np.array_equal(shock, shock_streamed)
    assert np.abs(shock).max() > 0.2 * G  # the bumps are felt: the plan is not the limit alone
    # speed and limit: the latest sample at or before each IMU sample (causal)
    speed = wheel["speed"][np.searchsorted(wheel.t, imu.t, side="right") - 1]
    limit = lim["speed_limit"][np.searchsorted(lim.t, imu.t, side="right") - 1]
    planner = VelocityPlanner.from_thesis_units(0.25, 1.0, nan_policy="hold")
    offline = planner.plan(shock, speed, t=imu.t, limit=limit)
    assert len(streamed) == len(imu)
    assert np.array_equal(streamed, offline)
    assert offline.min() < 11.0 - 1.0  # slowed below the limits by the shock


def test_a_log_without_laser_runs_speed_and_names_the_skipped_parts(bundle):
    perception = Perception.load(bundle)
    skipped = perception.bind(_drive(5.0))
    assert set(skipped) == {"terrain", "proactive", "camera"}
    assert "not in the bundle" in skipped["terrain"] and "no laser stream" in skipped["terrain"]
    assert skipped["camera"].startswith("not in the bundle")
    out = list(perception.run(_drive(5.0)))
    diag = [s for o in out if o.topic == "/diagnostics" for s in o.value["status"]]
    assert any("skipped" in s["message"] and "terrain" in s["name"] for s in diag)


def test_a_log_without_imu_has_nothing_to_run_for_a_speed_bundle(bundle):
    drive = _drive(5.0)
    del drive.streams["imu"]
    with pytest.raises(MissingStreamError, match="no IMU stream"):
        Perception.load(bundle).bind(drive)


def test_nan_messages_are_skipped_and_counted_on_the_diagnostic_topic(bundle):
    bad = (150, 151, 900)
    perception = Perception.load(bundle)
    out = list(perception.run(_drive(12.0, nan_at=bad)))
    speeds = [o.value for o in out if o.topic == "/perception/speed/reactive"]
    assert len(speeds) == 1200 - len(bad) and all(math.isfinite(v) for v in speeds)
    assert perception.summary()["skipped_nan"] == {"imu": 3}
    last = [o for o in out if o.topic == "/diagnostics"][-1]
    imu = next(s for s in last.value["status"] if s["name"].endswith(": imu"))
    assert imu["values"]["skipped_nan"] == "3" and imu["level"] == 1


def test_a_bundle_of_a_newer_format_is_refused_saying_so(bundle, tmp_path):
    import shutil

    newer = tmp_path / "newer"
    shutil.copytree(bundle, newer)
    doc = json.loads((newer / MANIFEST).read_text())
    doc["format_version"] += 1
    (newer / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(DataFormatError, match="newer learn2drive"):
        Perception.load(newer)
    log = tmp_path / "log.mcap"
    log.write_bytes(b"")
    outcome = run(["run", str(newer), str(log), "--output", str(tmp_path / "a.mcap")])
    assert_refused(outcome, newer / MANIFEST, says="newer learn2drive")
    assert not (tmp_path / "a.mcap").exists()


def test_run_refuses_an_output_that_is_not_mcap(bundle, tmp_path):
    log = tmp_path / "log.mcap"
    log.write_bytes(b"")
    outcome = run(["run", str(bundle), str(log), "--output", str(tmp_path / "a.bag")])
    assert_refused(outcome, tmp_path / "a.bag", says=".mcap")


def test_start_time_shifts_the_stamps(bundle):
    from learn2drive.perception.cli import _start_ns

    assert _start_ns(None, 5.0) == 0
    ns = _start_ns("2026-06-01T12:00:00Z", 5.0)
    assert ns + 5_000_000_000 == 1780315200 * 1_000_000_000
    assert _start_ns("2026-06-01T12:00:00", 0.0) == 1780315200 * 1_000_000_000


def test_run_writes_an_annotated_mcap_that_both_readers_read(bundle, tmp_path):
    from learn2drive.io import open_drive
    from learn2drive.io.mcap_writer import write_mcap
    from learn2drive.perception.run import TOPICS

    make_reader = pytest.importorskip("mcap.reader").make_reader
    drive = _drive(6.0, nan_at=(250,))
    log = write_mcap(drive, tmp_path / "log.mcap")
    out = tmp_path / "annotated.mcap"
    argv = ["run", str(bundle), str(log), "--output", str(out), "--start-time", "2026-06-01T12:00Z"]
    outcome = run(argv)
    assert outcome.code == 0, outcome.describe()
    assert "skipped terrain: not in the bundle" in outcome.stdout
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert schemas == TOPICS
    counts = {
        summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()
    }
    assert counts["/perception/speed/reactive"] == counts["/perception/shock"] == 600 - 1
    assert counts["/diagnostics"] == 5 and counts["/perception/terrain/scan"] == 0
    assert summary.statistics.message_start_time == 1780315200 * 10**9
    back = open_drive(out)
    assert len(back["perception_speed_reactive"]) == 599
    assert back["perception_speed_reactive"].kind == "speed"
    assert set(back.meta["skipped_topics"]) == {
        "/perception/shock",
        "/perception/terrain/grid",
        "/perception/camera/detections",
        "/perception/camera/boxes",
        "/diagnostics",
    }  # types learn2drive's reader has no stream kind for, listed by name
    assert back.span[0] == 1780315200.0
    outcome = run(argv)
    assert_refused(outcome, out, says="--overwrite")
