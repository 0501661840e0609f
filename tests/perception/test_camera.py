"""The camera part's learner on logs read back from MCAP: the laser teacher's windows, the student,
its agreement with the teacher on held-out frames; what it says when streams are missing; its
saved model round trip and the refusal of a damaged one."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from learn2drive.errors import DataFormatError
from learn2drive.io import Drive, FrameStream, PointCloud, TimeSeries, open_drive
from learn2drive.perception.camera import STUDENT_FILE, WINDOWS_FILE, CameraLearner


def _points():
    return FrameStream.from_items(
        "points", [0.0], [PointCloud(np.zeros((4, 3)), np.zeros(4))], frame_id="lidar"
    )


def _image():
    return FrameStream.from_items("images", [0.0], [np.zeros((8, 8, 3), np.uint8)], frame_id="cam")


def test_missing_says_which_stream_is_absent_and_what_the_log_has():
    imu = TimeSeries("imu", np.arange(3.0), {"accel": np.zeros((3, 3)), "gyro": np.zeros((3, 3))})
    odom = TimeSeries("odometry", np.arange(3.0), {"position": np.zeros((3, 3))})
    learner = CameraLearner()
    assert learner.missing(Drive("a", {"imu": imu, "odom": odom})) == (
        "no laser stream; the log has imu, odometry"
    )
    assert learner.missing(Drive("b", {"imu": imu, "lidar": _points()})) == (
        "no camera stream; the log has imu, points"
    )
    why = learner.missing(Drive("c", {"lidar": _points(), "cam": _image()}))
    assert why.startswith("no calibration between laser 'lidar' and camera 'cam'")


def test_a_pickle_in_place_of_the_student_is_refused_unopened(tmp_path):
    (tmp_path / STUDENT_FILE).write_bytes(pickle.dumps({"not": "a model"}))
    with pytest.raises(DataFormatError) as e:
        CameraLearner().load_model(tmp_path)
    assert str(tmp_path / STUDENT_FILE) in str(e.value) and "pickle" in str(e.value)


@pytest.fixture(scope="module")
def learned(kitti_mcap):
    drive = open_drive(kitti_mcap)
    learner = CameraLearner()
    assert learner.missing(drive) is None
    seen = []
    result = learner.learn([drive], random_state=0, progress=lambda *a: seen.append(a))
    return learner, drive, result, seen


@pytest.mark.slow
def test_learned_from_the_kitti_object_mcap(learned):
    learner, drive, result, seen = learned
    m = result.metrics
    assert (m["frames"], m["frames_held_out"]) == (3, 1)  # the tail frame is held out
    assert [s[:2] for s in seen] == [(1, 3), (2, 3), (3, 3)]
    assert m["windows_train"]["car"] > 0 and m["windows_train"]["non_car"] > 0
    assert m["windows_held_out"] > 0 and 0.0 <= m["agreement"] <= 1.0
    n = m["windows_train"]["car"] + m["windows_train"]["non_car"]
    assert f"3 frames teach little: {n} windows" in result.notes[0]
    assert result.params["student"]["K"] == learner.config.K


@pytest.mark.slow
def test_the_student_on_the_gti_test_crops_reports_its_accuracy(learned, shared_data):
    """Three frames teach little: the score is what it is (about 0.5-0.6 mean per-class accuracy
    when this was written), reported rather than required to be good."""
    learner, _, result, _ = learned
    score = learner.score_crops(result.model, shared_data / "images/vehicles/test", per_class=100)
    print(f"student from 3 KITTI frames on 200 GTI crops: {score}")
    assert (score["n_car"], score["n_noncar"]) == (100, 100)
    assert 0.0 <= score["car"] <= 1.0 and 0.0 <= score["noncar"] <= 1.0
    # the score says how little taught it: the two training frames and their windows
    train = result.metrics["windows_train"]
    assert score["trained_on"] == {"frames": 2, "windows": train["car"] + train["non_car"]}
    assert score["note"].startswith("2 frame(s) teach little")


@pytest.mark.slow
def test_saved_model_loads_and_predicts_the_same_and_damage_is_refused(learned, tmp_path):
    learner, _, result, _ = learned
    files = learner.save_model(result.model, tmp_path)
    assert files == [STUDENT_FILE, WINDOWS_FILE]
    back = learner.load_model(tmp_path)
    w = result.model.windows
    np.testing.assert_array_equal(back.windows.crops, w.crops)
    np.testing.assert_array_equal(back.held_out, result.model.held_out)
    assert back.config == result.model.config
    np.testing.assert_array_equal(
        back.pipeline.predict(list(w.crops)), result.model.pipeline.predict(list(w.crops))
    )
    data = (tmp_path / WINDOWS_FILE).read_bytes()
    (tmp_path / WINDOWS_FILE).write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFormatError) as e:
        learner.load_model(tmp_path)
    assert str(tmp_path / WINDOWS_FILE) in str(e.value)


@pytest.mark.slow
def test_update_retrains_on_kept_and_new_windows(learned, nuscenes_mcap):
    learner, _, result, _ = learned
    nus = open_drive(nuscenes_mcap)
    assert learner.missing(nus) is None  # calibration from the camera's K and the transforms
    updated = learner.update(result, [nus], random_state=0, progress=None)
    before = len(result.model.windows)
    assert updated.metrics["windows_from_before"] == before
    assert len(updated.model.windows) > before
    assert not updated.model.held_out[:before].any()  # earlier windows now all train
    assert updated.notes[0].startswith(
        f"update: retrained the student (codebook and classifier) on {before}"
    )
    assert "no held-out frames" in " ".join(updated.notes)  # one sweep: nothing to hold out


@pytest.mark.slow
def test_a_foreign_logs_camera_info_and_tf_static_calibrate_the_teacher(
    nuscenes_mcap, shared_data, tmp_path
):
    """Without learn2drive's description the standard messages alone (CameraInfo, /tf_static) give
    the teacher the same laser-to-image projection as the nuScenes reader's calibration."""
    from learn2drive.camera.teacher import CameraModel
    from learn2drive.perception.camera import camera_model, sensors_of
    from tests.io.test_mcap_writer import strip_learn2drive_topics

    plain = open_drive(strip_learn2drive_topics(nuscenes_mcap, tmp_path / "plain"))
    assert CameraLearner().missing(plain) is None
    sensors, _ = sensors_of(plain)
    image = plain[sensors.images][0]
    got = camera_model(plain, sensors, 0, image)
    want = CameraModel.from_drive(open_drive(shared_data / "lidar/nuscenes_sweep"))
    np.testing.assert_allclose(got.P, want.P, rtol=1e-6)  # /tf_static passes a quaternion
    assert got.size == want.size


@pytest.mark.slow
def test_learn_on_the_kitti_object_mcap_bundles_the_camera_student(
    kitti_mcap, shared_data, tmp_path
):
    """`learn2drive learn` on a log with laser + camera + calibration learns the camera part into
    the bundle, and the bundle loads back with a student that scores crops."""
    from learn2drive.perception.bundle import load_bundle
    from tests.badinput.harness import run

    out = tmp_path / "bundle"
    outcome = run(["learn", str(kitti_mcap), "--out", str(out)])
    assert outcome.code == 0, outcome.describe()
    bundle = load_bundle(out)
    assert "camera" in bundle.parts
    camera = bundle.parts["camera"]
    assert any("teach little" in n for n in camera.notes)  # 3 frames: said in the output
    test = shared_data / "images" / "vehicles" / "test"
    crops = sorted(p for p in test.rglob("*.png"))[:20]
    scores = camera.model.pipeline.decision_function([str(p) for p in crops])
    assert len(scores) == len(crops) and np.isfinite(scores).all()
