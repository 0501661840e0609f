"""Cars in whole camera frames (thesis 5.6): windows proposed by the laser's segments when a laser
and its calibration are there, sliding windows over the frame otherwise, each scored by a camera
student, then non-maximum suppression.

The laser proposals are the teacher's own (:func:`~learn2drive.camera.teacher.teach_frame`): every
segment in view projected into the image, car-shaped ones completed to a car's size, so the
student scores the windows it was taught on. All windows of a frame (or of many frames,
:meth:`CarDetector.detect_many`) are scored in one call of the student's batched path
(:meth:`~learn2drive.camera.student.StudentPipeline.car_score_batched`).

>>> keep = nms(np.array([[0, 0, 10, 10], [1, 1, 11, 11], [20, 0, 30, 10]]), np.array([1, 2, 0.5]))
>>> keep.tolist()
[1, 2]
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from learn2drive.camera.descriptors import as_gray
from learn2drive.camera.teacher import CameraModel, teach_frame
from learn2drive.camera.windows import sliding_windows
from learn2drive.errors import DataFormatError, ParameterError

#: Proposals whose shorter side is below this many pixels are not scored (a 64-pixel crop of a
#: box a few pixels high holds nothing a student can read).
MIN_SIDE = 12.0


def box_ious(box, boxes) -> np.ndarray:
    """Intersection over union of ``box`` (x0, y0, x1, y1) with each row of ``boxes``."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    iw = np.clip(np.minimum(box[2], b[:, 2]) - np.maximum(box[0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(box[3], b[:, 3]) - np.maximum(box[1], b[:, 1]), 0, None)
    inter = iw * ih
    union = (box[2] - box[0]) * (box[3] - box[1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = union - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def nms(boxes, scores, iou: float = 0.3) -> np.ndarray:
    """Greedy non-maximum suppression: indices of the boxes kept, best score first; a box is
    dropped when it overlaps a kept, better-scored box by more than ``iou`` (ties: the earlier
    box wins)."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    scores = np.asarray(scores, np.float64).reshape(-1)
    if len(boxes) != len(scores):
        raise ParameterError(f"{len(boxes)} boxes but {len(scores)} scores")
    order = np.argsort(-scores, kind="stable")
    keep = []
    alive = np.ones(len(order), bool)
    for k, i in enumerate(order):
        if not alive[k]:
            continue
        keep.append(int(i))
        rest = order[k + 1 :]
        alive[k + 1 :] &= box_ious(boxes[i], boxes[rest]) <= iou
    return np.asarray(keep, np.int64)


def laser_proposals(
    xyz, camera: CameraModel, *, seed: int = 0, min_side: float = MIN_SIDE, source: str = "scan"
) -> np.ndarray:
    """(n, 4) image boxes of the laser segments the camera sees (the teacher's boxes of every
    segment, not only those it calls cars), at least ``min_side`` pixels on their shorter side."""
    frame = teach_frame(np.asarray(xyz, np.float64), camera, seed=seed, source=source)
    boxes = np.array([b for b in frame.boxes if b is not None], np.float64).reshape(-1, 4)
    return boxes[np.minimum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]) >= min_side]


def crops_of(gray: np.ndarray, boxes, size: int = 64) -> np.ndarray:
    """The pixels of each box (clipped to the image) resized to ``size`` x ``size``: (n, size,
    size) uint8, as :func:`~learn2drive.camera.windows.crop` cuts them."""
    h, w = gray.shape[:2]
    out = np.empty((len(boxes), size, size), np.uint8)
    for k, b in enumerate(np.asarray(boxes, np.float64).reshape(-1, 4)):
        x0, y0 = int(np.floor(max(0, b[0]))), int(np.floor(max(0, b[1])))
        x1, y1 = int(np.ceil(min(w, b[2]))), int(np.ceil(min(h, b[3])))
        if x1 - x0 < 2 or y1 - y0 < 2:
            raise ParameterError(f"box {np.round(b, 1).tolist()} has no area in the {w}x{h} image")
        patch = np.ascontiguousarray(gray[y0:y1, x0:x1])
        interp = cv2.INTER_AREA if min(patch.shape) > size else cv2.INTER_LINEAR
        out[k] = cv2.resize(patch, (size, size), interpolation=interp)
    return out


@dataclasses.dataclass
class Detections:
    """Cars found in one frame: ``boxes`` (n, 4) x0, y0, x1, y1 pixels and ``scores`` (n,) of the
    kept windows (after NMS, best first, above the threshold), how the windows were proposed
    (``"laser"`` or ``"sliding"``) and how many were scored."""

    boxes: np.ndarray
    scores: np.ndarray
    proposals: str
    n_windows: int

    def __len__(self) -> int:
        return len(self.scores)


class CarDetector:
    """A camera student run over whole frames.

    Parameters
    ----------
    student : a fitted :class:`~learn2drive.camera.student.StudentPipeline`.
    threshold : windows scoring above it are cars (default: the student's own cut, 0 for a
        decision function, 0.5 for a probability).
    iou : the NMS overlap above which the weaker of two detections is dropped.
    window, stride, scales : the sliding windows (:func:`.windows.sliding_windows`;
        the teacher's negatives were cut on the same grid).
    seed : the laser teacher's seed (its ground fit).
    """

    def __init__(
        self,
        student,
        *,
        threshold: float | None = None,
        iou: float = 0.3,
        window: int = 64,
        stride: int = 32,
        scales=(1.0, 1.5, 2.0),
        seed: int = 0,
    ):
        if not 0.0 <= iou <= 1.0:
            raise ParameterError(f"iou must be in [0, 1], got {iou}")
        self.student = student
        self.threshold = (
            threshold
            if threshold is not None
            else (0.0 if student.score_kind == "decision_function" else 0.5)
        )
        self.iou = iou
        self.window, self.stride, self.scales = window, stride, tuple(scales)
        self.seed = seed

    def proposals(self, image, *, xyz=None, camera: CameraModel | None = None, source="frame"):
        """``(boxes, kind)``: the laser segments' boxes when ``xyz`` and ``camera`` are given, the
        sliding windows otherwise (none in an image smaller than the smallest window)."""
        h, w = np.asarray(image).shape[:2]
        if xyz is not None and camera is not None:
            return laser_proposals(xyz, camera, seed=self.seed, source=source), "laser"
        if min(w, h) < self.window * min(self.scales):
            return np.zeros((0, 4)), "sliding"
        grid = sliding_windows(
            (w, h), window=self.window, stride=self.stride, scales=self.scales, source=source
        )
        return grid, "sliding"

    def detect(self, image, *, xyz=None, camera: CameraModel | None = None, source="frame"):
        """The :class:`Detections` of one frame (RGB or gray array)."""
        return self.detect_many([image], xyz=[xyz], cameras=[camera], sources=[source])[0]

    def detect_many(self, images, *, xyz=None, cameras=None, sources=None) -> list[Detections]:
        """:meth:`detect` on many frames, every window of all of them scored in one batch."""
        images = list(images)
        n = len(images)
        xyz = list(xyz) if xyz is not None else [None] * n
        cameras = list(cameras) if cameras is not None else [None] * n
        sources = list(sources) if sources is not None else [f"frame {i}" for i in range(n)]
        if not len(xyz) == len(cameras) == len(sources) == n:
            raise ParameterError("one scan, camera and source per image (or None)")
        props, crops = [], []
        for img, pts, cam, src in zip(images, xyz, cameras, sources):
            gray = as_gray(img, source=src)
            if gray.shape[0] < 2 or gray.shape[1] < 2:
                raise DataFormatError(src, f"an image of {gray.shape[1]}x{gray.shape[0]} pixels")
            boxes, kind = self.proposals(gray, xyz=pts, camera=cam, source=src)
            props.append((boxes, kind))
            crops.append(crops_of(gray, boxes))
        all_crops = np.concatenate(crops) if crops else np.zeros((0, 64, 64), np.uint8)
        scores = self.student.car_score_batched(list(all_crops)) if len(all_crops) else np.zeros(0)
        out, start = [], 0
        for boxes, kind in props:
            s = scores[start : start + len(boxes)]
            start += len(boxes)
            car = np.flatnonzero(s > self.threshold)
            keep = car[nms(boxes[car], s[car], self.iou)]
            out.append(Detections(boxes[keep], s[keep], kind, len(boxes)))
        return out


def match(detected, truth, iou: float = 0.5) -> tuple[int, int, int]:
    """``(true positives, detections, true boxes)`` of one frame: each detection, best first, takes
    the unmatched true box it overlaps most if that overlap is at least ``iou`` (PASCAL VOC)."""
    detected = np.asarray(detected, np.float64).reshape(-1, 4)
    truth = np.asarray(truth, np.float64).reshape(-1, 4)
    free = np.ones(len(truth), bool)
    tp = 0
    for b in detected:
        if not free.any():
            break
        o = np.where(free, box_ious(b, truth), -1.0)
        j = int(np.argmax(o))
        if o[j] >= iou:
            free[j] = False
            tp += 1
    return tp, len(detected), len(truth)
