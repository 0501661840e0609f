"""The camera part of ``learn2drive run``: detections on each camera image, causal (outputs up to t
do not change when the log is cut at t), written as standard messages, and skipped by name when
the log has no camera."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from learn2drive.camera.experiments import StudentConfig
from learn2drive.camera.windows import WindowSet
from learn2drive.errors import MissingStreamError
from learn2drive.io import Drive, FrameStream, TimeSeries
from learn2drive.perception.annotate import Messages, write_annotated
from learn2drive.perception.bundle import Bundle
from learn2drive.perception.camera import CameraStudent
from learn2drive.perception.detect import MARKERS, TOPIC
from learn2drive.perception.part import PartLearned
from learn2drive.perception.run import Perception
from tests.camera.synthetic import textured_crop


def _noise(seed: int, shape=(64, 64)) -> np.ndarray:
    img = np.random.default_rng(seed).integers(20, 90, shape).astype(np.uint8)
    return cv2.GaussianBlur(img, (0, 0), 1.0)


@pytest.fixture(scope="module")
def bundle():
    """A bundle holding only a camera student (fitted on car-like crops against noise)."""
    cfg = StudentConfig(
        K=16, sizes=(8.0, 12.0, 16.0), classifier="linear", codebook_descriptors=1000
    )
    crops = [textured_crop(s) for s in range(8)] + [_noise(100 + s) for s in range(8)]
    labels = np.r_[np.ones(8), np.zeros(8)].astype(int)
    pipe = cfg.pipeline().fit(crops, labels)
    windows = WindowSet(np.array(crops), labels, np.zeros((16, 4)), ["synthetic"] * 16)
    student = CameraStudent(pipe, cfg, windows, np.zeros(16, bool))
    return Bundle(
        Path("in-memory"),
        {"camera": PartLearned({}, {}, student)},
        [],
        {"speed": "no IMU in the logs", "terrain": "no laser in the logs"},
        {},
        {},
    )


def _drive(n: int = 5) -> Drive:
    frames = []
    for i in range(n):
        f = _noise(10 + i, (192, 320))
        f[32:96, 32 * (i + 1) : 32 * (i + 1) + 64] = textured_crop(60 + i)  # a car moving right
        frames.append(np.dstack([f] * 3))
    imu = TimeSeries(
        "imu", np.arange(3 * n) / 30, {"accel": np.zeros((3 * n, 3)), "gyro": np.zeros((3 * n, 3))}
    )
    cam = FrameStream.from_items("images", np.arange(n) / 10, frames, frame_id="cam")
    return Drive("synthetic", {"camera": cam, "imu": imu})


def _bytes(outputs) -> list[tuple[float, str, bytes]]:
    msgs = Messages()
    return [
        (o.t, o.topic, msgs.serialize(o, int(round(o.t * 1e9))))
        for o in outputs
        if o.topic != "/diagnostics"  # latency is wall clock
    ]


def test_each_image_gets_its_detections_and_the_speed_part_is_named_as_skipped(bundle):
    perception = Perception(bundle)
    out = list(perception.run(_drive()))
    dets = [o for o in out if o.topic == TOPIC]
    assert [o.t for o in dets] == list(np.arange(5) / 10)
    assert [o.t for o in out if o.topic == MARKERS] == [o.t for o in dets]
    for i, o in enumerate(dets):
        assert o.value["proposals"] == "sliding" and o.value["frame_id"] == "cam"
        assert len(o.value["boxes"]) >= 1
        best = o.value["boxes"][0]
        x0 = 32 * (i + 1)
        inter = max(0, min(best[2], x0 + 64) - max(best[0], x0)) * max(
            0, min(best[3], 96) - max(best[1], 32)
        )
        assert inter / (2 * 64 * 64 - inter) >= 0.5  # IoU with the planted car
    assert "not in the bundle" in perception.skipped["speed"]
    assert set(perception.skipped) == {"speed", "terrain", "proactive"}


def test_camera_outputs_up_to_t_do_not_change_when_the_log_is_cut_at_t(bundle):
    drive = _drive()
    full = _bytes(Perception(bundle).run(drive))
    for cut in (0.1, 0.25):
        short = drive.slice(None, float(np.nextafter(cut, np.inf)))
        part = _bytes(Perception(bundle).run(short))
        assert part == [row for row in full if row[0] <= cut]
        assert sum(1 for row in part if row[1] == TOPIC) == int(cut * 10) + 1


def test_a_log_without_a_camera_skips_the_part_by_name(bundle):
    drive = _drive(2)
    del drive.streams["camera"]
    with pytest.raises(MissingStreamError, match="camera: no camera stream; the log has imu"):
        Perception(bundle).bind(drive)


def test_detections_are_written_as_vision_msgs_that_read_back(bundle, tmp_path):
    from rosbags.highlevel import AnyReader

    out = list(Perception(bundle).run(_drive(2)))
    path = write_annotated(out, tmp_path / "annotated.mcap") and tmp_path / "annotated.mcap"
    want = [o for o in out if o.topic == TOPIC]
    with AnyReader([path]) as reader:  # the schema comes from the file itself
        conns = [c for c in reader.connections if c.topic == TOPIC]
        assert conns[0].msgtype == "vision_msgs/msg/Detection2DArray"
        got = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
        marks = [c for c in reader.connections if c.topic == MARKERS]
        assert marks[0].msgtype == "visualization_msgs/msg/ImageMarker"
    assert len(got) == len(want) == 2
    for msg, o in zip(got, want):
        assert msg.header.frame_id == "cam" and len(msg.detections) == len(o.value["boxes"])
        d, b = msg.detections[0], o.value["boxes"][0]
        assert d.results[0].hypothesis.class_id == "car"
        assert d.results[0].hypothesis.score == pytest.approx(o.value["scores"][0])
        assert (d.bbox.center.position.x, d.bbox.size_x) == ((b[0] + b[2]) / 2, b[2] - b[0])


def test_an_image_with_nan_values_is_skipped_and_counted(bundle):
    drive = _drive(3)
    frames = [np.asarray(f, np.float32) / 255 for f in drive["camera"]]
    frames[1][5, 5, 0] = np.nan
    drive.streams["camera"] = FrameStream.from_items("images", np.arange(3) / 10, frames)
    perception = Perception(bundle)
    out = list(perception.run(drive))
    assert [o.t for o in out if o.topic == TOPIC] == [0.0, 0.2]
    assert perception.summary()["skipped_nan"] == {"camera": 1}


@pytest.mark.slow
def test_kitti_frames_get_laser_proposed_windows_causally(bundle, kitti_mcap):
    from learn2drive.camera.detect import laser_proposals
    from learn2drive.io import open_drive
    from learn2drive.perception.camera import camera_model, sensors_of

    drive = open_drive(kitti_mcap)
    perception = Perception(bundle)
    out = list(perception.run(drive))
    dets = [o for o in out if o.topic == TOPIC]
    sensors, _ = sensors_of(drive)
    assert [o.value["proposals"] for o in dets] == ["laser"] * 3
    for i, o in enumerate(dets):  # the windows are the teacher's segments of that frame's scan
        image = np.asarray(drive[sensors.images][i])
        boxes = laser_proposals(
            drive[sensors.points][i].xyz, camera_model(drive, sensors, i, image)
        )
        assert o.value["windows"] == len(boxes) > 0
        assert all(any(np.allclose(b, p) for p in boxes) for b in o.value["boxes"])
    short = drive.slice(None, float(np.nextafter(1.0, np.inf)))
    part = _bytes(Perception(bundle).run(short))
    assert part == [row for row in _bytes(out) if row[0] <= 1.0]
