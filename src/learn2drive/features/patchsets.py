"""Patch sets from video (thesis 4.4): Shi-Tomasi corners tracked by pyramidal Lucas-Kanade flow.

Every frame the tracked corners are carried forward and new corners are detected away from them;
a track ends when the flow cannot solve it, fails the forward-backward check, or leaves the valid
region (the image less half a patch, intersected with an optional mask such as the endoscope's
circle). A track whose motion is far from the frame's median motion (robust sigmas) is rejected:
it ends there, or with ``discard_outliers`` its earlier views are dropped too (the thesis's wording;
on the driving video that throws away lane-marking tracks that pass the forward-backward check,
so ending is the default). The forward-backward threshold is strict (0.15 px) because the SfM
check showed that 1 px let LK drift through: on the endoscopy sequence the fraction of sets whose
views fit one 3-D point within 3 px rose from 0.37 to 0.88. The patch
around the corner is saved in every frame: one set = views of one physical spot.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from learn2drive import images, savefile
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.progress import Progress

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class TrackerParams:
    """Corner detection (Shi-Tomasi), flow (pyramidal LK) and patch settings; pixels throughout."""

    max_corners: int = 150  # tracked corners at once (continuing + new)
    quality_level: float = 0.01  # Shi-Tomasi: fraction of the best corner's score
    min_distance: float = 10.0  # between corners, and between a new corner and a track
    corner_block_size: int = 7
    lk_window: int = 15
    lk_levels: int = 3
    fb_threshold: float = (
        0.15  # forward-backward error (px) that ends a track: 1.0 let drift through (SfM check)
    )
    outlier_k: float = 5.0  # robust sigmas from the frame's median motion
    outlier_min: float = 3.0  # ... but never closer than this to the median
    discard_outliers: bool = (
        False  # True: drop an outlier track's earlier views too; False: end it there
    )
    patch_size: int = 32
    min_track_length: int = 2  # sets with fewer views are dropped

    def __post_init__(self):
        checks = {
            "max_corners": self.max_corners >= 1,
            "quality_level": 0 < self.quality_level < 1,
            "min_distance": self.min_distance >= 0,
            "corner_block_size": self.corner_block_size >= 3,
            "lk_window": self.lk_window >= 3,
            "lk_levels": self.lk_levels >= 0,
            "fb_threshold": self.fb_threshold > 0,
            "outlier_k": self.outlier_k > 0,
            "outlier_min": self.outlier_min >= 0,
            "patch_size": self.patch_size >= 4,
            "min_track_length": self.min_track_length >= 1,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ParameterError(
                f"TrackerParams: invalid {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}"
            )


@dataclass
class TrackStats:
    """What happened to the tracks: every skip and every ending, counted."""

    frames: int = 0
    started: int = 0
    lost: int = 0  # LK status 0 (the flow could not solve it)
    fb_failed: int = 0  # forward-backward error above threshold
    left_region: int = 0  # patch would cross the image border or the mask
    outlier_tracks: int = 0  # motion far from the frame's median: ended (or discarded whole)
    short_tracks: int = 0  # dropped: fewer than min_track_length views
    frames_without_corners: int = 0


@dataclass
class PatchSets:
    """Patches grouped into sets; row i of every array describes patch i."""

    patches: np.ndarray  # (N, S, S, 3) uint8 BGR
    set_ids: np.ndarray  # (N,) int32, 0..n_sets-1
    frame_ids: np.ndarray  # (N,) int64, the source's frame id (file-name number or video index)
    xy: np.ndarray  # (N, 2) float32, corner position (x, y) in that frame, pixels
    source: str = ""
    params: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    @property
    def n_sets(self) -> int:
        return int(self.set_ids.max()) + 1 if len(self.set_ids) else 0

    def set_members(self) -> list[np.ndarray]:
        """Indices of the patches of each set, in frame order."""
        order = np.lexsort((self.frame_ids, self.set_ids))
        bounds = np.flatnonzero(np.diff(self.set_ids[order])) + 1
        return np.split(order, bounds)

    def save(self, path) -> Path:
        """One ``.npz`` (:data:`learn2drive.savefile.PATCH_SETS`, atomic): the arrays, with the
        source, tracker parameters and statistics in its header."""
        return savefile.write_npz(
            path,
            savefile.PATCH_SETS,
            {
                "patches": self.patches,
                "set_ids": self.set_ids,
                "frame_ids": self.frame_ids,
                "xy": self.xy,
            },
            meta={"source": self.source, "params": self.params, "stats": self.stats},
        )

    @classmethod
    def load(cls, path) -> "PatchSets":
        """Read a file written by :meth:`save`; a damaged, foreign or pre-versioning file, or one
        whose arrays disagree, is a :class:`DataFormatError` naming ``path``."""
        arrays, meta = savefile.read_npz(path, savefile.PATCH_SETS, _MEMBERS)
        counts = [len(arrays[k]) for k in ("patches", "set_ids", "frame_ids", "xy")]
        if len(set(counts)) > 1:
            raise DataFormatError(
                path, "{} patches, {} set ids, {} frame ids and {} positions".format(*counts)
            )
        ids = arrays["set_ids"]
        if len(ids) and (ids.min() < 0 or ids.max() >= 2**31):
            raise DataFormatError(path, "set ids must be in 0 .. 2^31 - 1")
        if not all(isinstance(meta.get(k, {}), dict) for k in ("params", "stats")):
            raise DataFormatError(path, "header 'params' and 'stats' must be JSON objects")
        return cls(
            arrays["patches"],
            ids.astype(np.int32),
            arrays["frame_ids"].astype(np.int64),
            arrays["xy"],
            source=str(meta.get("source", "")),
            params=meta.get("params", {}),
            stats=meta.get("stats", {}),
        )

    def subset(self, set_ids) -> "PatchSets":
        """Only the sets ``set_ids``, renumbered 0.. in that order."""
        set_ids = np.asarray(set_ids)
        new = np.full(self.n_sets, -1, np.int64)
        new[set_ids] = np.arange(len(set_ids))
        rows = np.flatnonzero(new[self.set_ids] >= 0)
        return PatchSets(
            self.patches[rows],
            new[self.set_ids[rows]].astype(np.int32),
            self.frame_ids[rows],
            self.xy[rows],
            source=self.source,
            params=self.params,
            stats=self.stats,
        )

    @classmethod
    def concat(cls, parts: list["PatchSets"]) -> "PatchSets":
        """The sets of several sources as one: set ids renumbered, and each source's frame ids
        shifted past the previous one's so that frames of different sources never share an id;
        ``stats`` holds each source's under its name."""
        if len(parts) == 1:
            return parts[0]
        set_off = np.cumsum([0] + [p.n_sets for p in parts[:-1]])
        frame_off = np.cumsum(
            [0] + [int(p.frame_ids.max()) + 1 if len(p.frame_ids) else 0 for p in parts[:-1]]
        )
        return cls(
            np.concatenate([p.patches for p in parts]),
            np.concatenate([p.set_ids + o for p, o in zip(parts, set_off)]).astype(np.int32),
            np.concatenate([p.frame_ids + o for p, o in zip(parts, frame_off)]).astype(np.int64),
            np.concatenate([p.xy for p in parts]),
            source="; ".join(p.source for p in parts),
            params=parts[0].params,
            stats={p.source: p.stats for p in parts},
        )


_MEMBERS = {
    "patches": savefile.Member("u", (None, None, None, None)),
    "set_ids": savefile.Member("iu", (None,)),
    "frame_ids": savefile.Member("iu", (None,)),
    "xy": savefile.Member("f", (None, 2)),
}


def iter_frames(source, *, pattern: str = "*", start: int = 0) -> Iterator[tuple[int, np.ndarray]]:
    """(frame id, BGR image) from a video file or a folder of images, in order, from position
    ``start`` on (a window of a long video: the frames before it are grabbed without being converted
    to images, and the files before it are not read).

    In a folder, files matching ``pattern`` with an image extension are frames in name order; a
    numeric file name is the frame id, else the position. Unreadable files and size changes raise.
    """
    source = Path(source)
    start = int(start)
    if start < 0:
        raise ParameterError(f"start must be >= 0, got {start}")
    if source.is_dir():
        files = sorted(p for p in source.glob(pattern) if p.suffix.lower() in IMAGE_EXTENSIONS)
        if not files:
            raise DataFormatError(source, f"no image files matching {pattern!r}")
        numeric = all(p.stem.isdigit() for p in files)
        shape = None
        for i, p in enumerate(files[start:], start):
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise DataFormatError(p, "cannot decode image", where=f"frame {i}")
            images.check_complete(p, where=f"frame {i}")
            if shape is not None and img.shape != shape:
                raise DataFormatError(
                    p,
                    f"frame size {img.shape[1]}x{img.shape[0]} differs from the first frame's "
                    f"{shape[1]}x{shape[0]}",
                    where=f"frame {i}",
                )
            shape = img.shape
            yield (int(p.stem) if numeric else i), img
        return
    if not source.is_file():
        raise DataFormatError(source, "no such video file or image folder")
    cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        raise DataFormatError(source, "cannot open as a video")
    try:
        i, shape = 0, None
        while i < start and cap.grab():
            i += 1
        if i < start:
            if i == 0:
                raise DataFormatError(source, "video has no decodable frames")
            return
        while True:
            ok, img = cap.read()
            if not ok:
                break
            if shape is not None and img.shape != shape:
                raise DataFormatError(
                    source,
                    f"frame size {img.shape[1]}x{img.shape[0]} differs from the first "
                    f"frame's {shape[1]}x{shape[0]}",
                    where=f"frame {i}",
                )
            shape = img.shape
            yield i, img
            i += 1
        if i == 0:
            raise DataFormatError(source, "video has no decodable frames")
        listed = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if i < listed - _count_slack(source, listed):
            raise DataFormatError(
                source,
                f"decoding stopped after {i} of the {listed} frames the container "
                "lists: the file is truncated or damaged",
                where=f"frame {i}",
            )
    finally:
        cap.release()


#: Containers whose frame count is read from a sample table, so exact; others' may be an estimate
#: (duration x rate) and are allowed 1 % + 1 frame of slack.
_EXACT_COUNT_SUFFIXES = (".mp4", ".m4v", ".mov", ".3gp")


def _count_slack(source: Path, listed: int) -> int:
    return 0 if source.suffix.lower() in _EXACT_COUNT_SUFFIXES else 1 + listed // 100


def read_mask(path, shape=None) -> np.ndarray:
    """A region mask (nonzero = valid) as bool, checked against the frame shape when given."""
    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise DataFormatError(path, "cannot read mask image")
    if shape is not None and mask.shape != tuple(shape[:2]):
        raise DataFormatError(
            path, f"mask is {mask.shape[1]}x{mask.shape[0]}, frames are {shape[1]}x{shape[0]}"
        )
    return mask > 0


def valid_region(shape, patch_size: int, mask: np.ndarray | None = None) -> np.ndarray:
    """Where a corner may sit so that its whole patch lies in the image (and inside the mask)."""
    h, w = shape[:2]
    lo, hi = patch_size // 2, patch_size - patch_size // 2
    valid = np.zeros((h, w), bool)
    valid[lo : h - hi + 1, lo : w - hi + 1] = True
    if mask is not None:
        if mask.shape != (h, w):
            raise DataFormatError(
                "mask", f"mask is {mask.shape[1]}x{mask.shape[0]}, frames are {w}x{h}"
            )
        eroded = (
            cv2.erode(mask.astype(np.uint8), np.ones((patch_size + 1, patch_size + 1), np.uint8))
            > 0
        )
        valid &= eroded
    return valid


def crop_patches(image: np.ndarray, xy: np.ndarray, size: int) -> np.ndarray:
    """Square patches of ``size`` around rounded positions (all inside the image), as (K, S, S, C):
    one gather from a sliding-window view, no per-patch loop."""
    img = image if image.ndim == 3 else image[..., None]
    corner = np.rint(xy).astype(np.intp) - size // 2
    windows = np.lib.stride_tricks.sliding_window_view(
        img, (size, size), axis=(0, 1)
    )  # (H', W', C, S, S)
    return windows.transpose(0, 1, 3, 4, 2)[corner[:, 1], corner[:, 0]]


def inside_region(valid: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Which (x, y) positions, rounded, fall on True pixels of ``valid``."""
    h, w = valid.shape
    r = np.rint(xy).astype(np.intp)
    ok = (r[:, 0] >= 0) & (r[:, 0] < w) & (r[:, 1] >= 0) & (r[:, 1] < h)
    out = np.zeros(len(xy), bool)
    out[ok] = valid[r[ok, 1], r[ok, 0]]
    return out


def extract_patch_sets(
    frames,
    params: TrackerParams = TrackerParams(),
    *,
    mask: np.ndarray | None = None,
    source: str = "",
    progress: Progress | None = None,
) -> PatchSets:
    """Track corners through ``frames`` (iterable of (frame id, BGR image)) and cut patch sets;
    ``progress(frames read, 0)`` as it goes (a video's length is not known before its end)."""
    lk = dict(
        winSize=(params.lk_window, params.lk_window),
        maxLevel=params.lk_levels,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
    )
    stats = TrackStats()
    out_patches, out_ids, out_frames, out_xy = [], [], [], []
    prev = valid = None
    pts = np.empty((0, 2), np.float32)
    ids = np.empty(0, np.int64)
    rejected: list[np.ndarray] = []
    next_id = 0
    shape = None
    for frame_id, image in frames:
        if shape is None:
            shape = image.shape
            valid = valid_region(shape, params.patch_size, mask)
            detect_mask = valid.astype(np.uint8) * 255
        elif image.shape != shape:
            raise DataFormatError(
                source or "frames",
                f"frame size {image.shape[1]}x{image.shape[0]} differs from "
                f"the first frame's {shape[1]}x{shape[0]}",
                where=f"frame {frame_id}",
            )
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        stats.frames += 1
        if len(pts):
            # each call builds both pyramids again: OpenCV's Python binding refuses prebuilt ones
            # (buildOpticalFlowPyramid output; opencv/opencv#4777), so they cannot be shared
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, gray, pts, None, **lk)
            back, st2, _ = cv2.calcOpticalFlowPyrLK(gray, prev, nxt, None, **lk)
            solved = (st.ravel() == 1) & (st2.ravel() == 1)
            fb_ok = np.linalg.norm(back - pts, axis=1) < params.fb_threshold
            inside = inside_region(valid, nxt)
            good = solved & fb_ok & inside
            stats.lost += int((~solved).sum())
            stats.fb_failed += int((solved & ~fb_ok).sum())
            stats.left_region += int((solved & fb_ok & ~inside).sum())
            if good.sum() >= 3:
                flow = nxt[good] - pts[good]
                resid = np.linalg.norm(flow - np.median(flow, axis=0), axis=1)
                limit = max(params.outlier_k * 1.4826 * np.median(resid), params.outlier_min)
                outlier = np.zeros(len(pts), bool)
                outlier[np.flatnonzero(good)[resid > limit]] = True
                stats.outlier_tracks += int(outlier.sum())
                if outlier.any() and params.discard_outliers:
                    rejected.append(ids[outlier])
                good &= ~outlier
            pts, ids = nxt[good], ids[good]
        room = params.max_corners - len(pts)
        if room > 0:
            m = detect_mask.copy()
            radius = int(params.min_distance)
            for x, y in np.rint(pts).astype(np.intp).tolist():  # no new corner near a track
                cv2.circle(m, (x, y), radius, 0, -1)
            new = cv2.goodFeaturesToTrack(
                gray,
                room,
                params.quality_level,
                params.min_distance,
                mask=m,
                blockSize=params.corner_block_size,
            )
            if new is not None:
                new = new.reshape(-1, 2).astype(np.float32)
                pts = np.vstack([pts, new])
                ids = np.concatenate([ids, np.arange(next_id, next_id + len(new))])
                next_id += len(new)
                stats.started += len(new)
        if not len(pts):
            stats.frames_without_corners += 1
        else:
            out_patches.append(crop_patches(image, pts, params.patch_size))
            out_ids.append(ids.copy())
            out_frames.append(np.full(len(pts), frame_id, np.int64))
            out_xy.append(pts.copy())
        prev = gray
        if progress is not None:
            progress(stats.frames, 0)
    if progress is not None:
        progress(stats.frames, stats.frames)
    if stats.frames == 0:
        raise DataFormatError(source or "frames", "no frames")
    if not out_ids:
        raise DataFormatError(source or "frames", f"no trackable corners in {stats.frames} frames")
    set_ids = np.concatenate(out_ids)
    keep = ~np.isin(set_ids, np.concatenate(rejected)) if rejected else np.ones(len(set_ids), bool)
    uniq, inverse, counts = np.unique(set_ids[keep], return_inverse=True, return_counts=True)
    long_enough = counts >= params.min_track_length
    stats.short_tracks = int((~long_enough).sum())
    keep[np.flatnonzero(keep)[~long_enough[inverse]]] = False
    if not keep.any():
        raise DataFormatError(
            source or "frames",
            f"no track lasted {params.min_track_length} frames "
            f"in {stats.frames} frames ({asdict(stats)})",
        )
    _, relabel = np.unique(set_ids[keep], return_inverse=True)
    patches = np.empty((int(keep.sum()),) + out_patches[0].shape[1:], out_patches[0].dtype)
    pos = start = 0
    for frame_patches in out_patches:  # the kept patches straight into one array: a single copy
        stop = start + len(frame_patches)
        kept = keep[start:stop]
        n = int(kept.sum())
        patches[pos : pos + n] = frame_patches[kept]
        pos, start = pos + n, stop
    return PatchSets(
        patches,
        relabel.astype(np.int32),
        np.concatenate(out_frames)[keep],
        np.concatenate(out_xy)[keep].astype(np.float32),
        source=str(source),
        params=asdict(params),
        stats=asdict(stats),
    )


def patch_sets_from(
    source,
    params: TrackerParams = TrackerParams(),
    *,
    mask_path=None,
    pattern: str = "*",
    progress: Progress | None = None,
) -> PatchSets:
    """Patch sets from a video file or image folder, with an optional mask image file."""
    frames = iter_frames(source, pattern=pattern)
    mask = None
    if mask_path is not None:
        first = next(frames)
        mask = read_mask(mask_path, first[1].shape)
        frames = _chain(first, frames)
    return extract_patch_sets(frames, params, mask=mask, source=str(source), progress=progress)


def _chain(first, rest):
    yield first
    yield from rest
