"""Logs for the parts' learners: the shared KITTI object frames, the nuScenes sweep and a stretch of
the dashcam video, each written as MCAP with ``write_mcap`` (into a temporary folder, never the
repository) and read back, as ``learn`` would read a fleet's log."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from learn2drive.io import Drive, FrameStream, open_drive
from learn2drive.io.mcap_writer import write_mcap


@pytest.fixture
def one_numba_thread():
    """Numba on one thread for the test: a few small patches, where thread launches would cost far
    more than the work."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(threads)


@pytest.fixture(scope="session")
def kitti_mcap(shared_data, tmp_path_factory):
    """The 3 KITTI object frames (velodyne, image_2, labels, calib) as one MCAP."""
    folder = shared_data / "lidar/kitti_object/data/object/training"
    if not folder.is_dir():
        pytest.skip("KITTI object frames not in the shared data")
    return write_mcap(open_drive(folder), tmp_path_factory.mktemp("kitti") / "kitti_object.mcap")


@pytest.fixture(scope="session")
def nuscenes_mcap(shared_data, tmp_path_factory):
    """The nuScenes sweep (LIDAR_TOP, CAM_FRONT, boxes, transforms) as one MCAP."""
    folder = shared_data / "lidar/nuscenes_sweep"
    if not folder.is_dir():
        pytest.skip("nuScenes sweep not in the shared data")
    return write_mcap(open_drive(folder), tmp_path_factory.mktemp("nus") / "nuscenes.mcap")


@pytest.fixture(scope="session")
def video_mcap(shared_data, tmp_path_factory):
    """The first 24 frames of the highway dashcam video, at half size, as a camera-only MCAP."""
    import cv2

    from learn2drive.features.patchsets import iter_frames

    video = shared_data / "video/driving/solidWhiteRight.mp4"
    if not video.is_file():
        pytest.skip("dashcam video not in the shared data")
    frames = []
    for _, bgr in iter_frames(video):
        small = cv2.resize(bgr, (480, 270), interpolation=cv2.INTER_AREA)
        frames.append(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))
        if len(frames) == 24:
            break
    drive = Drive(
        "dashcam",
        {"camera": FrameStream.from_items("images", np.arange(24) / 25, frames, frame_id="camera")},
    )
    return write_mcap(drive, tmp_path_factory.mktemp("video") / "dashcam.mcap")
