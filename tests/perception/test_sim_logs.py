"""``learn`` on a simulated drive written as MCAP (speed and terrain learned), and on the same drive
as a ROS 2 and a ROS 1 bag under foreign topic names (``--topics``): the same bundle parameters.
Simulating and writing the drive takes minutes: every test here is slow."""

from __future__ import annotations

import json

import pytest

from learn2drive.cli.topics import read_topic_file
from learn2drive.io.mcap_writer import write_mcap
from learn2drive.perception.bundle import MANIFEST
from learn2drive.perception.learn import learn
from learn2drive.sim import laser_set, simulate
from tests.badinput.harness import run
from tests.perception.bags import foreign_ros2, ros1_from_ros2, topics_toml

pytestmark = pytest.mark.slow

#: A short drive of the terrain experiment's road, two roof lasers at 1 degree; quick fits. The
#: calibrated human drives it (docs/human_driver.md): the default near-limit human follows the
#: limits within a few per cent, and on this drive's tail a constant speed matched it better than
#: the learned planner (2.46 against 2.69).
MILES, SEED = 1.2, 11
FAST = ["--restarts", "1", "--sweeps", "2", "--parts", "speed", "terrain"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sim-logs")
    drive = simulate("desert", MILES, SEED, lasers=laser_set(2, 1.0), human="calibrated")
    bag2 = write_mcap(drive, folder / "drive")  # a rosbag2 folder around one MCAP file
    mcap = next(bag2.glob("*.mcap"))
    ros2 = foreign_ros2(bag2, folder / "foreign-ros2")
    ros1 = ros1_from_ros2(ros2, folder / "foreign.bag")
    return {"mcap": mcap, "ros2": ros2, "ros1": ros1, "topics": topics_toml(folder / "map.toml")}


@pytest.fixture(scope="module")
def mcap_bundle(logs, tmp_path_factory):
    out = tmp_path_factory.mktemp("bundles") / "mcap"
    outcome = run(["learn", str(logs["mcap"]), "--out", str(out), *FAST])
    assert outcome.code == 0, outcome.describe()
    return json.loads((out / MANIFEST).read_text())


def test_mcap_learns_speed_and_terrain(mcap_bundle):
    assert set(mcap_bundle["parts"]) == {"speed", "terrain"}
    speed, terrain = mcap_bundle["parts"]["speed"], mcap_bundle["parts"]["terrain"]
    assert speed["metrics"]["test_loss"] > 0 and not any(
        "no speed limits" in n for n in speed["notes"]
    )
    # the learned planner drives the held-out tail more like the human than the best constant speed
    assert speed["metrics"]["beats_constant"], speed["metrics"]
    auroc = terrain["metrics"]["auroc"]
    assert set(auroc) == {
        "self-supervised",
        "z-difference, all lasers",
        "z-difference, closest laser",
    }
    assert all(0 <= a <= 1 for a in auroc.values())
    assert terrain["metrics"]["test_positives"] > 0 and terrain["metrics"]["train_positives"] > 0
    assert {f["name"] for f in terrain["files"]} >= {"terrain/classifier.json", "terrain/train.npz"}


@pytest.mark.parametrize("kind", ["ros2", "ros1"])
def test_foreign_bags_of_the_same_drive_give_the_same_parameters(logs, mcap_bundle, kind, tmp_path):
    out = tmp_path / kind
    argv = ["learn", str(logs[kind]), "--topics", str(logs["topics"]), "--out", str(out), *FAST]
    outcome = run(argv)
    assert outcome.code == 0, outcome.describe()
    doc = json.loads((out / MANIFEST).read_text())
    assert doc["logs"][0]["format"] == "rosbag"  # a .bag file and a rosbag2 folder alike
    assert doc["parts"]["speed"]["params"] == mcap_bundle["parts"]["speed"]["params"]
    # the same search path to the same 13 parameters; mu, the threshold between two scores, is
    # computed from point rates whose rpy went through a quaternion: equal to the last bits or so
    terrain = mcap_bundle["parts"]["terrain"]
    assert doc["parts"]["terrain"]["params"] == pytest.approx(terrain["params"], rel=1e-12)
    assert doc["parts"]["terrain"]["metrics"]["auroc"] == terrain["metrics"]["auroc"]


def test_two_dask_workers_learn_what_a_local_run_learns(logs, mcap_bundle, tmp_path):
    from learn2drive.parallel.cluster import client_for

    with client_for("threads", n_workers=2) as client:
        bundle = learn(
            [logs["mcap"]],
            out=tmp_path / "dask",
            parts=["speed", "terrain"],
            settings={"terrain": {"restarts": 1, "sweeps": 2}},
            client=client,
        )
    for part in ("speed", "terrain"):
        assert bundle.manifest["parts"][part]["params"] == mcap_bundle["parts"][part]["params"]


def test_update_warm_starts_terrain_with_another_log(logs, tmp_path):
    """The ROS 1 bag is the same drive under another digest: a new log to the bundle, so its events
    are added (twice the same events: this checks the mechanics, not a gain from new miles); the
    first log's held-out tail is folded in, the new log's tail held out."""
    first = learn(
        [logs["mcap"]],
        out=tmp_path / "b",
        parts=["terrain"],
        settings={"terrain": {"restarts": 1, "sweeps": 2}},
    )
    topics = read_topic_file(logs["topics"])
    second = learn([logs["ros1"]], out=tmp_path / "b", update=tmp_path / "b", topics=topics)
    terrain = second.parts["terrain"]
    before = first.parts["terrain"].metrics
    assert terrain.metrics["train_events"] == 2 * before["train_events"] + before["test_events"]
    assert terrain.metrics["test_events"] == before["test_events"]
    assert "of the warm-started and the from-scratch search" in terrain.notes[0]
    assert terrain.metrics["previous_auroc_on_this_test"] is not None
    assert [e["format"] for e in second.logs] == ["mcap", "rosbag"]
