"""The camera part of ``learn2drive run`` (thesis ch. 5): cars detected on every camera image by the
bundle's camera student (:class:`learn2drive.camera.detect.CarDetector`), causally.

On each image, the windows are the laser's segments (the teacher's boxes) of the newest scan at or
before the image, at most :data:`MAX_PAIR_GAP` older, when the log has a laser calibrated to that
camera; sliding windows over the frame otherwise. The calibration is the image's own (its KITTI
``calib`` frame at the same time, or the camera's projection and the static transforms). An
output at time t uses only messages at or before t: the image at t and the scan and calibration
before it. Its value (topic :data:`TOPIC`) holds the kept boxes (x0, y0, x1, y1 pixels), their
scores, how the windows were proposed and how many were scored.
"""

from __future__ import annotations

import numpy as np

from learn2drive.camera.detect import CarDetector
from learn2drive.errors import DataFormatError
from learn2drive.io import Drive
from learn2drive.perception.camera import MAX_PAIR_GAP, camera_model, sensors_of

#: The camera part's output topic (its message type is in ``run.TOPICS``).
TOPIC = "/perception/camera/detections"
#: The same boxes as a line list Foxglove's image panel draws over the camera image.
MARKERS = "/perception/camera/boxes"


def camera_part(bundle, drive: Drive) -> tuple[CameraRun | None, str | None]:
    """The camera part bound to ``drive``, or None and why it is skipped."""
    from learn2drive.perception.logs import streams_text

    if "camera" not in bundle.parts:
        why = bundle.skipped.get("camera", "the bundle has no such part")
        return None, f"not in the bundle ({why})"
    images = drive.of_kind("images")
    if not images:
        return None, f"no camera stream; the log has {streams_text(drive)}"
    sensors, _ = sensors_of(drive)
    return CameraRun(
        bundle.parts["camera"].model.pipeline, drive, sensors, next(iter(images))
    ), None


class CameraRun:
    """Detections on one camera stream of a log, message by message (:meth:`step`)."""

    def __init__(self, student, drive: Drive, sensors, images: str):
        self.detector = CarDetector(student)
        self.drive = drive
        self.sensors = sensors  # None: no calibrated laser, sliding windows only
        self.images = sensors.images if sensors is not None else images
        self.laser = sensors.points if sensors is not None else None
        self.streams = {self.images} | ({self.laser} if self.laser else set())
        self._scan = None  # (t, xyz) of the newest scan
        self._frame = 0  # index of the next image of the stream
        self.frame_id = drive[self.images].frame_id or self.images
        self.counts = {"laser": 0, "sliding": 0, "laser_failed": 0}  # frames by their windows

    def step(self, stream: str, t: float, message) -> list[tuple[str, dict]] | None:
        """Take one message (a scan or an image): ``(topic, value)`` of what it produced (an
        image: its detections, on :data:`TOPIC` and :data:`MARKERS`); None for an image with
        non-finite values, skipped (the caller counts it)."""
        if stream == self.laser:
            xyz = np.asarray(message.xyz, np.float64).reshape(-1, 3)
            self._scan = (t, xyz[np.isfinite(xyz).all(axis=1)])
            return []
        if stream != self.images:
            return []
        i = self._frame
        self._frame += 1
        image = np.asarray(message)
        if image.dtype.kind == "f" and not np.isfinite(image).all():
            return None
        source = f"{self.drive.name}:{self.images}:{i}"
        found = None
        if self._scan is not None and t - self._scan[0] <= MAX_PAIR_GAP and len(self._scan[1]):
            try:
                cam = camera_model(self.drive, self.sensors, i, image)
                found = self.detector.detect(image, xyz=self._scan[1], camera=cam, source=source)
            except DataFormatError:
                # no calibration for this image, or a scan the teacher cannot segment (none of it
                # in view): this frame slides windows, counted
                self.counts["laser_failed"] += 1
        if found is None:
            found = self.detector.detect(image, source=source)
        self.counts[found.proposals] += 1
        h, w = image.shape[:2]
        value = {
            "boxes": found.boxes,
            "scores": found.scores,
            "proposals": found.proposals,
            "windows": found.n_windows,
            "frame_id": self.frame_id,
            "width": int(w),
            "height": int(h),
        }
        return [(TOPIC, value), (MARKERS, value)]
