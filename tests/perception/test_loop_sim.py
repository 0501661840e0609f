"""``learn2drive sim --driver BUNDLE --system proactive`` with a bundle ``learn`` made on a
simulated desert drive with two lasers: the lasers cast in the loop feed the terrain part, the
proactive command drives, and the annotated MCAP holds the perception's outputs. Simulating and
learning take minutes: every test here is slow."""

from __future__ import annotations

import json

import numpy as np
import pytest

from learn2drive.io import open_drive
from learn2drive.io.mcap_writer import write_mcap
from learn2drive.perception.loop import ClosedLoop
from learn2drive.perception.run import Perception
from learn2drive.sim import laser_set, simulate
from tests.badinput.harness import run

pytestmark = pytest.mark.slow

#: The drive tests/perception/test_run_sim.py learns from: two lasers at 1 degree.
MILES, SEED = 1.2, 11


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    folder = tmp_path_factory.mktemp("loop-sim")
    log = write_mcap(simulate("desert", MILES, SEED, lasers=laser_set(2, 1.0)), folder / "d.mcap")
    out = folder / "bundle"
    argv = ["learn", str(log), "--out", str(out), "--restarts", "1", "--sweeps", "2"]
    outcome = run([*argv, "--parts", "speed", "terrain"])
    assert outcome.code == 0, outcome.describe()
    return out


def test_the_proactive_system_drives_with_the_lasers_cast_in_the_loop(bundle, tmp_path):
    perception = Perception.load(bundle)
    assert set(perception.bundle.parts) == {"speed", "terrain"}
    loop = ClosedLoop(
        perception, "desert", 0.03, SEED + 1, system="proactive", lasers=laser_set(2, 1.0)
    )
    outs = list(loop.outputs())
    drive = loop.drive()
    pro = [o.value for o in outs if o.topic == "/perception/speed/proactive"]
    assert np.array_equal(np.asarray(pro[:-1]), loop.commands[:-1])
    scans = [o for o in outs if o.topic == "/perception/terrain/scan"]
    assert len(scans) > 0.9 * (len(drive["laser_0"].t) + len(drive["laser_1"].t))
    assert any(o.value["events"] is not None for o in scans)
    limit = drive["speed_limit"]["speed_limit"]
    assert np.all(loop.commands[:-1] <= limit[:-1])


def test_sim_driver_writes_the_annotated_mcap(bundle, tmp_path):
    out, annotated = tmp_path / "loop.mcap", tmp_path / "loop-annotated.mcap"
    argv = ["sim", "--route", "desert", "--miles", "0.02", "--lasers", "2"]
    argv += ["--laser-resolution", "1", "--driver", str(bundle), "-o", str(out)]
    argv += ["--annotated", str(annotated), "--start-time", "2026-06-01T12:00:00Z"]
    outcome = run(argv)
    assert outcome.code == 0, outcome.describe()
    doc = json.loads(out.with_suffix(".json").read_text())
    assert doc["system"] == "proactive"
    assert {"laser_0", "laser_1", "imu"} <= set(doc["latency"])
    make_reader = pytest.importorskip("mcap.reader").make_reader
    with open(annotated, "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = {
        summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()
    }
    drive = open_drive(out)
    assert counts["/perception/speed/proactive"] == len(drive["imu"])
    assert counts["/perception/terrain/scan"] > 0.9 * sum(
        len(drive[n]) for n in ("laser_0", "laser_1")
    )
