"""The camera part as the system layer sees it (thesis ch. 5): from a log with laser, camera and
calibration, the laser teacher's windows, the camera student trained on them, and the student's
agreement with the teacher on held-out frames (the tail of each log).

Calibration comes from the log: the KITTI object layout's ``calib`` frames, or the camera's
projection (its stream's ``meta`` ``P`` or ``K``, or a ``sensor_msgs/CameraInfo`` per frame) with
the laser and camera extrinsics in ``drive.transforms``.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from learn2drive import savefile
from learn2drive.camera.experiments import StudentConfig
from learn2drive.camera.modelfile import load_model as load_pipeline
from learn2drive.camera.modelfile import save_model as save_pipeline
from learn2drive.camera.teacher import CameraModel, teach_frame
from learn2drive.camera.windows import WindowSet, labelled_windows
from learn2drive.errors import DataFormatError, Learn2DriveError
from learn2drive.io.drive import Drive, FrameStream
from learn2drive.perception.part import PartLearned, Progress

#: The student ``learn`` trains: the project's pipeline with a small codebook (a short log's few
#: hundred windows cannot fill the thesis's K = 1000 words).
STUDENT = StudentConfig(K=100, power=0.5, codebook_descriptors=50_000)
#: Negative windows kept per frame (drawn with the seed): the teacher finds a few cars a frame.
MAX_NEGATIVES = 40
#: Fraction of each log's frames, at its end, held out to score the student against the teacher.
HELD_OUT = 0.25
#: Most frames taught per log, evenly spread over it (the teacher takes seconds a frame).
MAX_FRAMES = 200
#: Largest time between an image and the laser scan it is paired with, s.
MAX_PAIR_GAP = 0.1
#: Below this many frames a note says how little the student could learn.
FEW_FRAMES = 20
#: The windows kept in the bundle (grey 64 x 64 crops, labels, boxes, held-out flags).
WINDOWS = savefile.CAMERA_WINDOWS
_WINDOW_MEMBERS = {
    "crops": savefile.Member("u", (None, 64, 64)),
    "labels": savefile.Member("iu", (None,)),
    "boxes": savefile.Member("f", (None, 4)),
    "held_out": savefile.Member("b", (None,)),
}
STUDENT_FILE, WINDOWS_FILE = "camera_student.npz", "camera_windows.npz"


@dataclasses.dataclass
class CameraStudent:
    """What the camera part learned: the fitted student Pipeline (images -> car 1 / non-car 0), its
    configuration, and the teacher's windows (grey crops) with ``held_out`` marking those of frames
    the student did not train on."""

    pipeline: object
    config: StudentConfig
    windows: WindowSet
    held_out: np.ndarray


def _kinds(drive: Drive) -> str:
    return ", ".join(dict.fromkeys(s.kind for s in drive.streams.values())) or "no streams"


def _relative(drive: Drive, lidar: str, camera: str) -> np.ndarray | None:
    """4 x 4 laser -> camera coordinates from the static transforms, or None."""
    tf = drive.transforms
    if lidar in tf and camera in tf and tf[lidar].parent == tf[camera].parent:
        return np.linalg.inv(tf[camera].matrix) @ tf[lidar].matrix
    if camera in tf and tf[camera].parent == lidar:
        return np.linalg.inv(tf[camera].matrix)
    if lidar in tf and tf[lidar].parent == camera:
        return np.asarray(tf[lidar].matrix, np.float64)
    return None


def _kitti_calib(drive: Drive) -> FrameStream | None:
    calib = drive.streams.get("calib")
    return calib if isinstance(calib, FrameStream) and calib.kind == "calib" else None


def _projection(stream: FrameStream, i: int) -> np.ndarray | None:
    """3 x 4 camera frame -> pixels of frame ``i``: meta ``P``, else ``[K | 0]``, else its
    CameraInfo's ``P``."""
    meta = stream.meta
    if np.shape(meta.get("P")) == (3, 4):
        return np.asarray(meta["P"], np.float64)
    if np.shape(meta.get("K")) == (3, 3):
        return np.c_[np.asarray(meta["K"], np.float64), np.zeros(3)]
    info = stream.camera_info_at(i)
    return None if info is None else np.asarray(info.P, np.float64)


@dataclasses.dataclass
class Sensors:
    """The streams the part learns from in one drive."""

    points: str
    images: str


def sensors_of(drive: Drive) -> tuple[Sensors | None, str | None]:
    """The laser and the calibrated camera the part learns from, or None and why not."""
    points, images = drive.of_kind("points"), drive.of_kind("images")
    if not points:
        return None, f"no laser stream; the log has {_kinds(drive)}"
    if not images:
        return None, f"no camera stream; the log has {_kinds(drive)}"
    lidar_name, lidar = next(iter(points.items()))
    for name, s in images.items():
        if _kitti_calib(drive) is not None and re.fullmatch(r"image_\d", name):
            return Sensors(lidar_name, name), None
        if len(s) and _projection(s, 0) is not None:
            if _relative(drive, lidar.frame_id or lidar_name, s.frame_id or name) is not None:
                return Sensors(lidar_name, name), None
    return None, (
        f"no calibration between laser {lidar_name!r} and camera "
        f"{', '.join(repr(n) for n in images)} (camera intrinsics and laser / camera transforms, "
        "or KITTI calib frames)"
    )


def camera_model(drive: Drive, sensors: Sensors, i: int, image: np.ndarray) -> CameraModel:
    """The laser-to-pixel projection of image frame ``i``: from the KITTI ``calib`` frame at its
    time, else the camera's projection times the laser-to-camera transform."""
    stream = drive[sensors.images]
    size = (int(image.shape[1]), int(image.shape[0]))
    calib = _kitti_calib(drive)
    if calib is not None:
        rows = np.flatnonzero(calib.t == stream.t[i])
        if not len(rows):
            raise DataFormatError(
                calib.source or drive.name, f"no calib frame at t = {stream.t[i]:g}"
            )
        return CameraModel.from_kitti(calib[int(rows[0])], size, camera=int(sensors.images[-1]))
    lidar = drive[sensors.points]
    P = _projection(stream, i)
    rel = _relative(drive, lidar.frame_id or sensors.points, stream.frame_id or sensors.images)
    if P is None or rel is None:
        raise DataFormatError(
            stream.source or drive.name, f"frame {i} of {sensors.images!r} has no calibration"
        )
    return CameraModel(P @ rel, size, stream.source)


def _grey(crops: np.ndarray) -> np.ndarray:
    import cv2

    if crops.ndim == 3:
        return crops
    return np.array([cv2.cvtColor(c, cv2.COLOR_RGB2GRAY) for c in crops], np.uint8).reshape(
        (len(crops), *crops.shape[1:3])
    )


def _teach(
    drives: list[Drive],
    *,
    seed: int,
    max_negatives: int,
    held_out: float,
    max_frames: int,
    progress,
) -> tuple[WindowSet, np.ndarray, dict]:
    """The teacher's windows of every paired frame, and which belong to held-out (tail) frames."""
    frames = []  # (drive, sensors, image index, scan index, held out)
    unpaired = 0
    for drive in drives:
        sensors, why = sensors_of(drive)
        if sensors is None:
            raise Learn2DriveError(f"camera: drive {drive.name!r}: {why}")
        images, scans = drive[sensors.images], drive[sensors.points]
        pairs = []
        for i, t in enumerate(images.t):
            j = int(np.argmin(np.abs(scans.t - t))) if len(scans) else -1
            if j < 0 or abs(scans.t[j] - t) > MAX_PAIR_GAP:
                unpaired += 1
                continue
            pairs.append((i, j))
        if len(pairs) > max_frames:
            pairs = [pairs[k] for k in np.linspace(0, len(pairs) - 1, max_frames).astype(int)]
        n_held = max(1, int(round(len(pairs) * held_out))) if len(pairs) > 1 else 0
        frames += [
            (drive, sensors, i, j, k >= len(pairs) - n_held) for k, (i, j) in enumerate(pairs)
        ]
    sets, held, cars = [], [], 0
    for n, (drive, sensors, i, j, tail) in enumerate(frames):
        image = np.asarray(drive[sensors.images][i])
        scan = drive[sensors.points]
        cam = camera_model(drive, sensors, i, image)
        where = f"{drive.name}: {sensors.points} frame {j}"
        boxes = teach_frame(scan[j].xyz, cam, seed=seed, source=where).car_boxes
        cars += len(boxes)
        w = labelled_windows(
            image,
            boxes,
            max_negatives=max_negatives,
            seed=seed,
            source=f"{drive.name}:{sensors.images}:{i}",
        )
        sets.append(dataclasses.replace(w, crops=_grey(w.crops)))
        held.append(np.full(len(w), tail))
        if progress is not None:
            progress(n + 1, len(frames), drive.name)
    windows = WindowSet.concatenate(sets)
    if not len(windows):
        windows.crops = np.zeros((0, 64, 64), np.uint8)
    facts = {
        "frames": len(frames),
        "frames_held_out": int(sum(f[4] for f in frames)),
        "frames_unpaired": unpaired,
        "teacher_car_boxes": cars,
    }
    return windows, (np.concatenate(held) if held else np.zeros(0, bool)), facts


def _agreement(pipeline, windows: WindowSet) -> dict:
    """The student's agreement with the teacher's labels, overall and per class (None: no
    window to score)."""
    if not len(windows):
        return {"agreement": None, "agreement_car": None, "agreement_non_car": None}
    pred = np.asarray(pipeline.predict(list(windows.crops)))
    y = windows.labels
    return {
        "agreement": float((pred == y).mean()),
        "agreement_car": float((pred[y == 1] == 1).mean()) if (y == 1).any() else None,
        "agreement_non_car": float((pred[y == 0] == 0).mean()) if (y == 0).any() else None,
    }


class CameraLearner:
    """The laser teaches the camera (thesis 5.4-5.5): :class:`PartLearner` of the camera part."""

    name = "camera"

    def __init__(
        self,
        config: StudentConfig = STUDENT,
        *,
        max_negatives: int = MAX_NEGATIVES,
        held_out: float = HELD_OUT,
        max_frames: int = MAX_FRAMES,
    ):
        self.config = config
        self.max_negatives = max_negatives
        self.held_out = held_out
        self.max_frames = max_frames

    def missing(self, drive: Drive) -> str | None:
        return sensors_of(drive)[1]

    def _params(self) -> dict:
        return {
            "student": dataclasses.asdict(self.config),
            "student_label": self.config.label,
            "max_negatives_per_frame": self.max_negatives,
            "held_out_fraction": self.held_out,
            "max_frames_per_log": self.max_frames,
            "max_pair_gap_s": MAX_PAIR_GAP,
        }

    def _fit(self, train: WindowSet, what: str):
        counts = np.bincount(train.labels, minlength=2)
        if counts.min() == 0:
            raise Learn2DriveError(
                f"camera: {what}: the teacher's {len(train)} training windows are all "
                f"{'non-car' if counts[1] == 0 else 'car'}; the student needs both"
            )
        return self.config.pipeline().fit(list(train.crops), train.labels)

    def _learned(self, student: CameraStudent, facts: dict, notes: list[str]) -> PartLearned:
        w, held = student.windows, student.held_out
        train = w.labels[~held]
        metrics = {
            **facts,
            "windows_train": {"car": int((train == 1).sum()), "non_car": int((train == 0).sum())},
            "windows_held_out": int(held.sum()),
            **_agreement(student.pipeline, w.subset(np.flatnonzero(held))),
        }
        if facts["frames"] < FEW_FRAMES:
            notes.append(
                f"{facts['frames']} frames teach little: {len(train)} windows "
                f"({metrics['windows_train']['car']} car, {metrics['windows_train']['non_car']} "
                "non-car) trained the student"
            )
        if not held.any():
            notes.append("no held-out frames (a log of one frame): agreement not measured")
        return PartLearned(self._params(), metrics, student, notes)

    def learn(
        self, drives: list[Drive], *, random_state: int, progress: Progress | None
    ) -> PartLearned:
        windows, held, facts = _teach(
            drives,
            seed=random_state,
            max_negatives=self.max_negatives,
            held_out=self.held_out,
            max_frames=self.max_frames,
            progress=progress,
        )
        pipe = self._fit(windows.subset(np.flatnonzero(~held)), "learn")
        return self._learned(CameraStudent(pipe, self.config, windows, held), facts, [])

    def update(
        self,
        previous: PartLearned,
        drives: list[Drive],
        *,
        random_state: int,
        progress: Progress | None,
    ) -> PartLearned:
        """Retrain the student on every window the bundle keeps (earlier held-out ones included)
        and the new logs' training windows; the new logs' tails are held out. The codebook and
        classifier are fitted again on all of them: the student has no incremental fit."""
        old: CameraStudent = previous.model
        new, held, facts = _teach(
            drives,
            seed=random_state,
            max_negatives=self.max_negatives,
            held_out=self.held_out,
            max_frames=self.max_frames,
            progress=progress,
        )
        windows = WindowSet.concatenate([old.windows, new])
        if not len(windows):
            windows.crops = np.zeros((0, 64, 64), np.uint8)
        flags = np.concatenate([np.zeros(len(old.windows), bool), held])
        pipe = self._fit(windows.subset(np.flatnonzero(~flags)), "update")
        facts["windows_from_before"] = len(old.windows)
        note = (
            f"update: retrained the student (codebook and classifier) on {len(old.windows)} "
            f"earlier windows + {int((~held).sum())} new; held out the new logs' tails"
        )
        return self._learned(CameraStudent(pipe, self.config, windows, flags), facts, [note])

    def save_model(self, model: CameraStudent, folder: Path) -> list[str]:
        folder = Path(folder)
        save_pipeline(folder / STUDENT_FILE, model.pipeline, model.config)
        w = model.windows
        savefile.write_npz(
            folder / WINDOWS_FILE,
            WINDOWS,
            {
                "crops": w.crops,
                "labels": w.labels.astype(np.int64),
                "boxes": w.boxes.astype(np.float64),
                "held_out": model.held_out.astype(bool),
            },
            meta={"source": list(w.source)},
            compressed=True,
        )
        return [STUDENT_FILE, WINDOWS_FILE]

    def load_model(self, folder: Path) -> CameraStudent:
        folder = Path(folder)
        saved = load_pipeline(folder / STUDENT_FILE)
        path = folder / WINDOWS_FILE
        arrays, meta = savefile.read_npz(path, WINDOWS, _WINDOW_MEMBERS)
        n = len(arrays["labels"])
        source = meta.get("source")
        if not (
            len(arrays["crops"]) == len(arrays["boxes"]) == len(arrays["held_out"]) == n
            and isinstance(source, list)
            and len(source) == n
            and all(isinstance(s, str) for s in source)
            and set(np.unique(arrays["labels"]).tolist()) <= {0, 1}
        ):
            raise DataFormatError(
                path, f"windows arrays disagree ({n} labels) or labels are not 0 / 1"
            )
        try:
            config = StudentConfig(
                **{k: tuple(v) if isinstance(v, list) else v for k, v in saved.config.items()}
            )
        except TypeError as exc:
            raise DataFormatError(
                folder / STUDENT_FILE, f"bad student configuration: {exc}"
            ) from None
        windows = WindowSet(
            arrays["crops"], arrays["labels"].astype(np.int64), arrays["boxes"], source
        )
        return CameraStudent(saved.pipeline, config, windows, arrays["held_out"])

    def score_crops(self, model: CameraStudent, folder, *, per_class: int | None = None) -> dict:
        """Accuracy of the student on labelled crops laid out as ``vehicles/`` and
        ``non-vehicles/`` (the shared GTI test set): per class and their mean, with counts, the
        frames and windows the student trained on, and a note when they were few;
        ``per_class`` takes the first that many of each class (in name order)."""
        from learn2drive.camera.dataset import load_crops
        from learn2drive.camera.descriptors import read_gray
        from learn2drive.camera.experiments import Score

        crops = load_crops(folder)
        idx = np.arange(len(crops))
        if per_class is not None:
            idx = np.concatenate([np.flatnonzero(crops.labels == c)[:per_class] for c in (1, 0)])
        crops = crops.subset(idx)
        pred = model.pipeline.predict([read_gray(p) for p in crops.paths])
        out = Score.of(crops.labels, pred, crops.groups).as_dict()
        trained = ~np.asarray(model.held_out, bool)
        frames = len({s for s, t in zip(model.windows.source, trained) if t})
        out["trained_on"] = {"frames": frames, "windows": int(trained.sum())}
        if frames < FEW_FRAMES:
            out["note"] = (
                f"{frames} frame(s) teach little: the student trained on {int(trained.sum())} "
                "windows, so this accuracy is what so few frames give, not what the camera part "
                "reaches from a fleet's logs"
            )
        return out
