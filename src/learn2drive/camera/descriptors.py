"""Keypoint descriptors per image window (thesis 5.5.1): SIFT or RootSIFT, at detected or dense
keypoints.

The thesis used SURF at detected keypoints. SURF is patented and in no OpenCV wheel, so SIFT stands
in (RootSIFT: Arandjelovic & Zisserman 2012, the Hellinger-mapped SIFT). On 64 x 64 crops the SIFT
detector finds few keypoints, so a dense grid of keypoints at a few scales is offered as well.

All descriptors of a set of windows live in one :class:`FeatureSet` (one array, per-image offsets),
so that millions of descriptors stay compact (SIFT values are integers 0-255: stored as uint8).
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numba
import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin, clone

from learn2drive import images
from learn2drive.errors import DataFormatError, ParameterError

DETECTORS = ("dense", "sift")
DESCRIPTORS = ("sift", "rootsift")
#: OpenCV's SIFT layout is (row * 4 + column) * 8 + orientation bin; the left-right mirror of each
#: bin.
MIRROR_BINS = np.array(
    [(r * 4 + 3 - c) * 8 + (4 - o) % 8 for r in range(4) for c in range(4) for o in range(8)]
)


@numba.njit(cache=True, nogil=True)
def _rootsift(d):  # pragma: no cover - compiled
    """RootSIFT of uint8 SIFT rows (n, 128): sqrt(d / sum(d)) in float32, one pass. The sum of
    128 bytes is exact in float32, so this equals NumPy's ``np.sqrt(d / d.sum(1))`` bit for bit."""
    n, m = d.shape
    out = np.empty((n, m), np.float32)
    for i in range(n):
        s = 0
        for j in range(m):
            s += d[i, j]
        t = np.float32(s) if s > 0 else np.float32(1e-12)
        for j in range(m):
            out[i, j] = np.sqrt(np.float32(d[i, j]) / t)
    return out


@dataclasses.dataclass
class FeatureSet:
    """Descriptors of many windows: ``descriptors`` (N, 128) uint8, ``xy`` (N, 2) keypoint positions
    as fractions of the window's width and height in [0, 1), ``scale`` (N,) keypoint size in pixels,
    and ``offsets`` (n_images + 1,): image ``i`` owns rows ``offsets[i]:offsets[i + 1]``. ``kind``
    is the descriptor ("sift" or "rootsift"), applied by :meth:`float_descriptors`."""

    descriptors: np.ndarray
    xy: np.ndarray
    scale: np.ndarray
    offsets: np.ndarray
    kind: str = "sift"

    def __len__(self) -> int:
        return len(self.offsets) - 1

    @property
    def counts(self) -> np.ndarray:
        """Number of descriptors per image."""
        return np.diff(self.offsets)

    @property
    def image_index(self) -> np.ndarray:
        """For every descriptor, the image it belongs to."""
        return np.repeat(np.arange(len(self)), self.counts)

    def float_descriptors(self, rows: slice | None = None) -> np.ndarray:
        """Descriptors as float32 with unit L2 norm (SIFT as Lowe normalises it; RootSIFT: square
        root of the L1-normalised SIFT, which has unit L2 norm by construction). All-zero
        descriptors stay 0."""
        if self.kind == "rootsift":
            return _rootsift(self.descriptors[rows if rows is not None else slice(None)])
        d = self.descriptors[rows if rows is not None else slice(None)].astype(np.float32)
        n = np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
        return d / np.maximum(n, 1e-12)

    def subset(self, idx) -> FeatureSet:
        """The feature set of images ``idx`` (in that order)."""
        idx = np.asarray(idx, dtype=np.int64)
        if idx.dtype == bool or (idx.size and (idx.min() < -len(self) or idx.max() >= len(self))):
            raise ParameterError(f"image indices must be in [0, {len(self)})")
        counts = self.counts[idx]
        rows = (
            np.concatenate([np.arange(self.offsets[i], self.offsets[i + 1]) for i in idx])
            if len(idx)
            else np.zeros(0, np.int64)
        )
        return FeatureSet(
            self.descriptors[rows],
            self.xy[rows],
            self.scale[rows],
            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            self.kind,
        )

    def mirrored(self, window: int = 64) -> FeatureSet:
        """The features of every window mirrored left-right, without extracting again: for upright
        keypoints (the dense grid) SIFT of the mirrored window at the mirrored keypoint x' = w - 1 -
        x is exactly this window's SIFT with the 4 x 4 cells mirrored (column c -> 3 - c) and each
        gradient direction theta reflected to pi - theta (orientation bin o -> (4 - o) mod 8)."""
        return FeatureSet(
            self.descriptors[:, MIRROR_BINS],
            self.mirrored_xy(window),
            self.scale.copy(),
            self.offsets.copy(),
            self.kind,
        )

    def mirrored_xy(self, window: int = 64) -> np.ndarray:
        """The keypoint positions of :meth:`mirrored`."""
        xy = self.xy.copy()
        xy[:, 0] = np.clip(
            (window - 1 - self.xy[:, 0] * window) / window, 0.0, np.nextafter(1.0, 0.0)
        )
        return xy

    def with_kind(self, kind: str) -> FeatureSet:
        """The same descriptors read as ``kind`` (SIFT and RootSIFT share the stored SIFT
        values)."""
        if kind not in DESCRIPTORS:
            raise ParameterError(f"descriptor must be one of {DESCRIPTORS}, not {kind!r}")
        return dataclasses.replace(self, kind=kind)

    @classmethod
    def concatenate(cls, sets: Sequence[FeatureSet]) -> FeatureSet:
        if not sets:
            raise ParameterError("nothing to concatenate")
        counts = np.concatenate([s.counts for s in sets])
        return cls(
            np.concatenate([s.descriptors for s in sets]),
            np.concatenate([s.xy for s in sets]),
            np.concatenate([s.scale for s in sets]),
            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            sets[0].kind,
        )

    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.descriptors, self.xy, self.scale, self.offsets))


def read_gray(path) -> np.ndarray:
    """An image file as a 2-D uint8 gray array; :class:`DataFormatError` for unreadable or empty
    files."""
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(path, "no such image file")
    if path.stat().st_size == 0:
        raise DataFormatError(path, "empty file (0 bytes)")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None or img.size == 0:
        raise DataFormatError(path, "not a readable image (OpenCV could not decode it)")
    images.check_complete(path)
    return img


def as_gray(image, *, source: str = "image") -> np.ndarray:
    """An RGB / gray array (uint8 or float in [0, 1]) or a path, as a 2-D uint8 gray array."""
    if isinstance(image, (str, Path)):
        return read_gray(image)
    img = np.asarray(image)
    if img.size == 0 or img.ndim not in (2, 3):
        raise DataFormatError(
            source, f"an image must be a non-empty H x W or H x W x 3 array, got shape {img.shape}"
        )
    if img.dtype != np.uint8:
        if not np.issubdtype(img.dtype, np.floating):
            raise DataFormatError(source, f"image dtype must be uint8 or float, got {img.dtype}")
        img = np.clip(np.nan_to_num(img) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if img.ndim == 3:
        if img.shape[2] == 1:
            img = img[:, :, 0]
        elif img.shape[2] in (3, 4):
            img = cv2.cvtColor(np.ascontiguousarray(img[:, :, :3]), cv2.COLOR_RGB2GRAY)
        else:
            raise DataFormatError(
                source, f"an image must have 1, 3 or 4 channels, got {img.shape[2]}"
            )
    return np.ascontiguousarray(img)


#: The simulated camera change (:func:`camera_change`): ranges each crop's settings are drawn from,
#: uniformly (gamma log-uniformly), a proxy of another camera, lens and cropping hand: framing
#: (scale, shift), resolution, focus, tone curve, exposure, sensor noise and compression. Fixed
#: before any test crop was seen (docs/presets.md).
CAMERA_CHANGE = {
    "scale": (0.9, 1.1),
    "shift_px": (-2.0, 2.0),
    "resolution_px": (32, 64),
    "blur_sigma": (0.0, 1.0),
    "gamma": (0.7, 1.4),
    "contrast": (0.7, 1.3),
    "brightness": (-20.0, 20.0),
    "noise_sigma": (0.0, 4.0),
    "jpeg_quality": (40, 90),
}


def camera_change(img: np.ndarray, seed: int) -> np.ndarray:
    """``img`` (2-D uint8) as another camera might have taken it (the ranges of
    :data:`CAMERA_CHANGE`): rescaled and shifted a little (reflected border), shrunk to a lower
    resolution and enlarged back, blurred, put through a gamma / contrast / brightness change, given
    Gaussian noise and JPEG coded. The draw depends on ``seed`` and the image's pixels only (same
    image and seed, same bytes)."""
    r = CAMERA_CHANGE
    rng = np.random.default_rng([int(seed), zlib.crc32(np.ascontiguousarray(img).tobytes())])
    h, w = img.shape
    s = rng.uniform(*r["scale"])
    M = cv2.getRotationMatrix2D((w / 2 - 0.5, h / 2 - 0.5), 0.0, s)
    M[:, 2] += rng.uniform(*r["shift_px"], size=2)
    out = cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    side = int(rng.integers(r["resolution_px"][0], r["resolution_px"][1] + 1))
    if side < min(h, w):
        small = cv2.resize(out, (side, side), interpolation=cv2.INTER_AREA)
        out = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    sigma = rng.uniform(*r["blur_sigma"])
    f = out.astype(np.float32) / 255.0
    if sigma > 0.05:
        f = cv2.GaussianBlur(f, (0, 0), sigma)
    f = f ** np.float32(np.exp(rng.uniform(*np.log(r["gamma"]))))
    mean = f.mean()
    f = (
        (f - mean) * np.float32(rng.uniform(*r["contrast"]))
        + mean
        + np.float32(rng.uniform(*r["brightness"]) / 255)
    )
    f += rng.normal(0.0, rng.uniform(*r["noise_sigma"]) / 255, f.shape).astype(np.float32)
    out = np.clip(f * 255.0 + 0.5, 0, 255).astype(np.uint8)
    quality = int(rng.integers(r["jpeg_quality"][0], r["jpeg_quality"][1] + 1))
    _, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)


#: The training-time augmentation (:func:`augment`): ranges of each crop's geometric change, drawn
#: uniformly: tighter (zoom in), off-centre (shift) and slightly oblique (vertical shear) crops. The
#: zoom range is disjoint from :data:`CAMERA_CHANGE`'s scale and nothing photometric is drawn, so
#: the validation proxy is not copied. No preset uses it (``StudentConfig.augment``): it lowered CV
#: (docs/presets.md).
AUGMENT = {"zoom": (1.1, 1.3), "shift_px": (-6.0, 6.0), "shear": (-0.15, 0.15)}


def augment(img: np.ndarray, seed: int) -> np.ndarray:
    """``img`` (2-D uint8) zoomed in about its centre, shifted and sheared vertically (y += shear *
    (x - c)) by one seeded draw from :data:`AUGMENT` (reflected border). The draw depends on
    ``seed`` and the image's pixels only, and is independent of :func:`camera_change`'s draw for the
    same seed."""
    r = AUGMENT
    rng = np.random.default_rng([int(seed), zlib.crc32(np.ascontiguousarray(img).tobytes()), 1])
    h, w = img.shape
    z, sh = rng.uniform(*r["zoom"]), rng.uniform(*r["shear"])
    tx, ty = rng.uniform(*r["shift_px"], size=2)
    cx, cy = w / 2 - 0.5, h / 2 - 0.5
    M = np.array([[z, 0.0, cx - z * cx + tx], [z * sh, z, cy - z * cy - z * sh * cx + ty]])
    return cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)


#: The framing augmentation (:func:`reframe`): ranges of each training crop's copy, drawn
#: uniformly, to frame a KITTI crop as the GTI camera crops do (issue 23): tighter (zoom in about a
#: point drawn so the zoomed window stays inside the crop: off-centre, cut by the crop's edges,
#: never a border fill) and with the lower contrast of the GTI crops (gray sd 34-39 against 56 for
#: the KITTI cars). No blur: the zoom's interpolation already brings the KITTI cars' median
#: Laplacian variance from 728 to 220, inside the GTI folders' 150-864. Declared at 05:37 UTC,
#: before any student with it was scored (docs/camera_viewpoints.md).
REFRAME = {"zoom": (1.0, 1.3), "y_shift_share": 0.5, "contrast": (0.6, 1.0)}


def reframe(img: np.ndarray, seed: int) -> np.ndarray:
    """``img`` (2-D uint8) cropped tighter and off-centre, as one seeded draw from :data:`REFRAME`:
    a zoom ``z`` about a centre moved by up to the whole margin ``(w - w / z) / 2`` sideways and
    ``y_shift_share`` of it up or down (so every output pixel comes from inside the crop), then
    its contrast about the mean scaled. The draw depends on ``seed`` and the image's pixels only,
    and is independent of :func:`augment`'s and :func:`camera_change`'s draws for the same seed."""
    r = REFRAME
    rng = np.random.default_rng([int(seed), zlib.crc32(np.ascontiguousarray(img).tobytes()), 2])
    h, w = img.shape
    z = rng.uniform(*r["zoom"])
    mx, my = (w - w / z) / 2, (h - h / z) / 2 * r["y_shift_share"]
    cx, cy = w / 2 - 0.5 + rng.uniform(-mx, mx), h / 2 - 0.5 + rng.uniform(-my, my)
    M = np.array([[z, 0.0, w / 2 - 0.5 - z * cx], [0.0, z, h / 2 - 0.5 - z * cy]])
    f = cv2.warpAffine(
        img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101
    ).astype(np.float32)
    mean = f.mean()
    f = (f - mean) * np.float32(rng.uniform(*r["contrast"])) + mean
    return np.clip(f + 0.5, 0, 255).astype(np.uint8)


#: OpenCV's SIFT constants (modules/features2d/src/sift.simd.hpp): the base image's blur, the
#: assumed camera blur, a descriptor cell's width in keypoint scales, the clip of a normalised
#: descriptor value and the factor of the byte descriptor.
_SIFT_SIGMA, _SIFT_INIT_SIGMA, _SIFT_SCL, _SIFT_MAG_THR, _SIFT_INT = 1.6, 0.5, 3.0, 0.2, 512.0


@numba.njit(cache=True, nogil=True)
def _orientation_channels(mag, ori, out):  # pragma: no cover - compiled
    """Spread each pixel's gradient magnitude over the two nearest of 8 orientation bins (linear
    in the angle, as OpenCV's SIFT does): ``out`` (n, 8, h, w) from ``mag`` and ``ori`` (degrees)
    (n, h, w)."""
    per_deg = np.float32(8.0) / np.float32(360.0)
    n, h, w = mag.shape
    for a in range(n):
        for r in range(h):
            for c in range(w):
                obin = ori[a, r, c] * per_deg
                o0 = int(np.floor(obin))
                f = obin - np.float32(o0)
                if o0 < 0:
                    o0 += 8
                if o0 >= 8:
                    o0 -= 8
                m = mag[a, r, c]
                v1 = m * f
                out[a, o0, r, c] += m - v1
                out[a, (o0 + 1) % 8, r, c] += v1


def _cell_weights(centres: np.ndarray, size: float, side: int) -> np.ndarray:
    """(len(centres) * 4, side - 2): the weight of interior pixel row (or column) 1..side-2 in the
    4 descriptor cells along that axis of each keypoint at ``centres``, OpenCV's Gaussian window
    times the linear interpolation between cells (its radius and cell bounds included)."""
    hist_width = np.float32(_SIFT_SCL) * np.float32(np.float32(size) * np.float32(0.5))
    radius = min(
        int(np.rint(np.float32(hist_width * np.float32(np.sqrt(2.0)) * np.float32(2.5)))),
        int(np.sqrt(2.0 * side * side)),
    )
    pix = np.arange(1, side - 1)
    out = np.zeros((len(centres), 4, side - 2), np.float32)
    for k, centre in enumerate(np.rint(centres).astype(np.int64)):
        i = (pix - centre).astype(np.float32)
        rot = i * (np.float32(1.0) / hist_width)
        cell = rot + np.float32(1.5)
        ok = (cell > -1) & (cell < 4) & (np.abs(pix - centre) <= radius)
        gauss = np.exp(rot * rot * np.float32(-1.0 / 8.0)).astype(np.float32)
        for b in range(4):
            out[k, b] = np.where(ok, gauss * np.maximum(0.0, 1.0 - np.abs(cell - b)), 0.0)
    return out.reshape(len(centres) * 4, side - 2)


def dense_sift(images: np.ndarray, coords: np.ndarray, sizes: Sequence[float]) -> np.ndarray:
    """Upright SIFT descriptors of every image of ``images`` (n, w, w) uint8 at the grid
    ``coords`` x ``coords`` (pixels) for each keypoint size of ``sizes``: (n, len(sizes) *
    len(coords)^2, 128) uint8, keypoints ordered by size, row, column (as
    :meth:`DescriptorExtractor._grid`), what OpenCV's ``SIFT.compute`` gives at those keypoints up
    to float32 rounding.

    OpenCV blurs the image to sigma 1.6 and, for each keypoint, adds every pixel's gradient into
    4 x 4 cells x 8 orientations with a Gaussian weight and trilinear interpolation. For upright
    keypoints on one grid both the Gaussian and the cell interpolation are products of a row and
    a column weight, so a descriptor is ``rows @ channel @ columns`` for each orientation channel:
    two BLAS products over all images and keypoints instead of a loop over pixels per keypoint.
    """
    images = np.asarray(images)
    n, side = len(images), images.shape[1]
    if not n:
        return np.zeros((0, len(sizes) * len(coords) ** 2, 128), np.uint8)
    sig = float(np.sqrt(np.float32(max(_SIFT_SIGMA**2 - _SIFT_INIT_SIGMA**2, 0.01))))
    base = np.stack(
        [cv2.GaussianBlur(im.astype(np.float32), (0, 0), sig, sigmaY=sig) for im in images]
    )
    dx = base[:, 1:-1, 2:] - base[:, 1:-1, :-2]
    dy = base[:, :-2, 1:-1] - base[:, 2:, 1:-1]
    flat_x = np.ascontiguousarray(dx).reshape(-1, side - 2)
    flat_y = np.ascontiguousarray(dy).reshape(-1, side - 2)
    ori = cv2.phase(flat_x, flat_y, angleInDegrees=True).reshape(dx.shape)
    mag = cv2.magnitude(flat_x, flat_y).reshape(dx.shape)
    chan = np.zeros((n, 8, side - 2, side - 2), np.float32)
    _orientation_channels(mag, ori, chan)
    g = len(coords)
    weights = [_cell_weights(np.asarray(coords), s, side) for s in sizes]
    cols = np.concatenate([wt.T for wt in weights], axis=1)  # (side - 2, sizes * g * 4)
    t = (chan.reshape(-1, side - 2) @ cols).reshape(n * 8, side - 2, len(sizes), g * 4)
    out = np.empty((n, len(sizes), g, g, 128), np.float32)
    for k, wt in enumerate(weights):
        d = np.matmul(wt, t[:, :, k, :]).reshape(n, 8, g, 4, g, 4)  # image, orient, y, row, x, col
        out[:, k] = d.transpose(0, 2, 4, 3, 5, 1).reshape(n, g, g, 128)
    raw = out.reshape(n, -1, 128)
    thr = np.sqrt(np.einsum("nkd,nkd->nk", raw, raw))[..., None] * np.float32(_SIFT_MAG_THR)
    np.minimum(raw, thr, out=raw)
    norm = np.sqrt(np.einsum("nkd,nkd->nk", raw, raw))[..., None]
    raw *= np.float32(_SIFT_INT) / np.maximum(norm, np.finfo(np.float32).eps)
    np.minimum(raw, 255.0, out=raw)
    return np.rint(raw, out=raw).astype(np.uint8)


class DescriptorExtractor(TransformerMixin, BaseEstimator):
    """Images -> :class:`FeatureSet` of keypoint descriptors (stateless transformer).

    Parameters
    ----------
    detector : "dense" (a grid every ``step`` pixels at each OpenCV KeyPoint size in ``sizes``;
    OpenCV
        describes every one on the crop itself, blurred to sigma 1.6, with 4 x 4 cells of 1.5 x size
        px, so a descriptor spans 6 x size px, cut off at the crop's border) or "sift" (the SIFT
        detector with ``contrast_threshold``; the thesis used detected keypoints with "very low
        thresholds").
    descriptor : "sift" or "rootsift".
    window : side of the square the window is resized to before extraction (64: the crops' size).
    mirror : extract from the left-right mirrored window (training-set augmentation: a mirrored car
        is still a car, so it doubles the labelled data for free).
    source_size : if set, shrink the window to this many pixels and enlarge it back first: what a
        segment of that size carries (fig. 5.8, accuracy vs segment size).
    camera_seed : if set, each window is first put through :func:`camera_change` with this seed (the
        validation proxy of a camera change; not part of a student).
    augment_seed : if set, each window (after the mirror) is put through :func:`augment` with this
    seed
        (training-time augmentation: extra training crops framed as the test crops might be).
    smooth : if set, a Gaussian blur of this sigma (pixels) before the descriptors: a student step
        that evens out differences in sharpness between cameras.
    equalize : contrast-limited adaptive histogram equalisation (CLAHE, 4 x 4 tiles) before the
        descriptors: a student step that evens out local contrast.
    train_mirror : the training windows (:meth:`keypoint_windows`, :meth:`fit_resample`) include
        every window's left-right mirror image (a mirrored car is still a car); not ``transform``.
    train_augment_seed : if set, those mirror images also go through :func:`augment` with this seed.
    reframe_seed : if set, each window (after the augmentation) is put through :func:`reframe` with
        this seed (framed tighter and off-centre, contrast lowered, as the GTI camera crops are).
    train_reframe_seed : if set, the training windows also include every window's :func:`reframe`
        copy with this seed (described by :meth:`transform_batched`: equal to OpenCV's up to
        rounding, some 7 times faster).
    batched : :meth:`transform` computes the dense grid's descriptors by :meth:`transform_batched`.
    n_jobs : processes that extract blocks of 500 windows in parallel (joblib); the same result.

    As the first step of a student (:class:`~learn2drive.camera.student.StudentPipeline`) it makes
    the training set: :meth:`fit_resample` adds the mirror images and drops the windows without
    keypoints with their labels (thesis 5.6.2), so no caller filters the windows first.
    """

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.requires_fit = False  # stateless: fit only checks the parameters
        return tags

    def __init__(
        self,
        *,
        detector: str = "dense",
        descriptor: str = "rootsift",
        window: int = 64,
        step: int = 8,
        sizes: Sequence[float] = (8.0, 12.0, 16.0),
        contrast_threshold: float = 0.01,
        edge_threshold: float = 10.0,
        mirror: bool = False,
        source_size: int | None = None,
        camera_seed: int | None = None,
        smooth: float | None = None,
        equalize: bool = False,
        augment_seed: int | None = None,
        train_mirror: bool = False,
        train_augment_seed: int | None = None,
        reframe_seed: int | None = None,
        train_reframe_seed: int | None = None,
        batched: bool = False,
        n_jobs: int = 1,
    ):
        self.detector = detector
        self.descriptor = descriptor
        self.window = window
        self.step = step
        self.sizes = sizes
        self.contrast_threshold = contrast_threshold
        self.edge_threshold = edge_threshold
        self.mirror = mirror
        self.source_size = source_size
        self.camera_seed = camera_seed
        self.smooth = smooth
        self.equalize = equalize
        self.augment_seed = augment_seed
        self.train_mirror = train_mirror
        self.train_augment_seed = train_augment_seed
        self.reframe_seed = reframe_seed
        self.train_reframe_seed = train_reframe_seed
        self.batched = batched
        self.n_jobs = n_jobs

    def _validate(self) -> None:
        if self.detector not in DETECTORS:
            raise ParameterError(f"detector must be one of {DETECTORS}, not {self.detector!r}")
        if self.descriptor not in DESCRIPTORS:
            raise ParameterError(
                f"descriptor must be one of {DESCRIPTORS}, not {self.descriptor!r}"
            )
        if int(self.window) < 16:
            raise ParameterError(f"window must be at least 16 pixels, got {self.window}")
        if int(self.step) < 1 or not len(self.sizes) or min(self.sizes) <= 0:
            raise ParameterError(
                "step must be >= 1 and sizes a non-empty list of positive keypoint sizes"
            )
        if self.source_size is not None and not 4 <= int(self.source_size) <= int(self.window):
            raise ParameterError(
                "source_size must be between 4 and the window "
                f"({self.window}), got {self.source_size}"
            )
        if self.smooth is not None and not self.smooth > 0:
            raise ParameterError(
                f"smooth must be a positive blur sigma in pixels (or None), got {self.smooth}"
            )
        if self.train_augment_seed is not None and not self.train_mirror:
            raise ParameterError(
                "train_augment_seed applies to the mirror images: it needs train_mirror"
            )
        if isinstance(self.n_jobs, bool) or int(self.n_jobs) != self.n_jobs or self.n_jobs == 0:
            raise ParameterError(f"n_jobs must be a whole number other than 0, got {self.n_jobs!r}")
        if not self.contrast_threshold > 0:
            raise ParameterError(
                f"contrast_threshold must be positive, got {self.contrast_threshold}"
            )

    def fit(self, X=None, y=None):
        self._validate()
        return self

    def keypoint_windows(
        self, X, *, mirror: bool | None = None, reframe: bool | None = None, describe=None
    ):
        """The windows a student learns from: the descriptors of every window of ``X``, then
        (``mirror``; default ``train_mirror``) of every window's mirror image, then (``reframe``;
        default: ``train_reframe_seed`` is set) of every window's :func:`reframe` copy, without the
        windows that have no keypoints (thesis 5.6.2). Returns ``(features, rows)``: window ``i``
        of ``features`` is window ``rows[i]`` of ``X``. ``describe(extractor, X) -> FeatureSet``
        computes descriptors (default ``extractor.transform(X)``; the experiments pass their cached
        extraction). On the upright dense grid a mirror image's descriptors are the window's with
        the bins mirrored (:meth:`FeatureSet.mirrored`, exact); else the mirror images are
        extracted."""
        X = list(X)
        mirror = self.train_mirror if mirror is None else bool(mirror)
        reframe = self.train_reframe_seed is not None if reframe is None else bool(reframe)
        if reframe and self.train_reframe_seed is None:
            raise ParameterError("reframed training windows need train_reframe_seed")
        describe = describe or (lambda extractor, images: extractor.transform(images))
        feats = describe(self, X)
        parts, rows = [feats], [np.arange(len(X))]
        if mirror:
            if self.detector == "dense" and self.train_augment_seed is None:
                parts.append(feats.mirrored(int(self.window)))
            else:
                parts.append(
                    describe(
                        clone(self).set_params(mirror=True, augment_seed=self.train_augment_seed),
                        X,
                    )
                )
            rows.append(rows[0])
        if reframe:
            copy = clone(self).set_params(reframe_seed=self.train_reframe_seed, batched=True)
            parts.append(describe(copy, X))
            rows.append(rows[0])
        feats, rows = FeatureSet.concatenate(parts), np.concatenate(rows)
        keep = np.flatnonzero(feats.counts > 0)
        return feats.subset(keep), rows[keep]

    def fit_resample(self, X, y):
        """The training set made from windows ``X`` with labels ``y``: ``(features, labels)`` of
        :meth:`keypoint_windows` (mirror images when ``train_mirror``; no window without
        keypoints)."""
        y = np.asarray(y)
        X = list(X)
        if len(y) != len(X):
            raise ParameterError(f"{len(X)} windows but {len(y)} labels")
        feats, rows = self.keypoint_windows(X)
        return feats, y[rows]

    def _grid_coords(self) -> np.ndarray:
        """The dense grid's x (and y) positions, pixels of the ``window`` x ``window`` image."""
        w, s = int(self.window), int(self.step)
        margin = s // 2
        return (
            np.arange(margin, w - margin + 1e-9, s, dtype=np.float32)
            if w > 2 * margin
            else np.array([w / 2], np.float32)
        )

    def _grid(self) -> list:
        coords = self._grid_coords()
        # angle 0: upright descriptors (OpenCV's default -1 turns them by 1 degree, which breaks the
        # exact mirror symmetry used by FeatureSet.mirrored)
        return [
            cv2.KeyPoint(float(x), float(y), float(size), 0.0)
            for size in self.sizes
            for y in coords
            for x in coords
        ]

    def _preparer(self):
        """``prepare(i, image)``: window ``i`` as the 2-D uint8 ``window`` x ``window`` image the
        descriptors are taken from (resized, then the optional changes in :meth:`transform`'s
        order)."""
        w = int(self.window)
        clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(4, 4)) if self.equalize else None

        def prepare(i, image):
            img = as_gray(
                image, source=str(image) if isinstance(image, (str, Path)) else f"image {i}"
            )
            if img.shape != (w, w):
                img = cv2.resize(
                    img,
                    (w, w),
                    interpolation=cv2.INTER_AREA if min(img.shape) > w else cv2.INTER_LINEAR,
                )
            if self.source_size is not None and int(self.source_size) < w:
                small = cv2.resize(img, (int(self.source_size),) * 2, interpolation=cv2.INTER_AREA)
                img = cv2.resize(small, (w, w), interpolation=cv2.INTER_LINEAR)
            if self.camera_seed is not None:
                img = camera_change(img, self.camera_seed)
            if self.mirror:
                img = np.ascontiguousarray(img[:, ::-1])
            if self.augment_seed is not None:
                img = augment(img, self.augment_seed)
            if self.reframe_seed is not None:
                img = reframe(img, self.reframe_seed)
            if clahe is not None:
                img = clahe.apply(img)
            if self.smooth is not None:
                img = cv2.GaussianBlur(img, (0, 0), float(self.smooth))
            return img

        return prepare

    def transform_batched(self, X: Iterable, *, block: int = 64) -> FeatureSet:
        """:meth:`transform` computed over many windows at once: on the dense grid the SIFT
        descriptors of ``block`` windows come from a few BLAS products (:func:`dense_sift`) instead
        of OpenCV window by window; equal to :meth:`transform` up to float32 rounding (a
        descriptor value of 0-255 may differ by one where OpenCV's float sum lands next to a
        half). The "sift" detector is :meth:`transform` itself."""
        self._validate()
        if self.detector != "dense":
            return self.transform(X)
        prepare = self._preparer()
        w = int(self.window)
        grid = self._grid()
        xy = np.clip(
            np.array([kp.pt for kp in grid], np.float32) / w, 0.0, np.nextafter(1.0, 0.0)
        ).astype(np.float32)
        size = np.array([kp.size for kp in grid], np.float32)
        X = list(X)
        parts = []
        for s in range(0, len(X), int(block)):
            imgs = np.stack([prepare(s + i, x) for i, x in enumerate(X[s : s + int(block)])])
            parts.append(dense_sift(imgs, self._grid_coords(), tuple(self.sizes)))
        n = len(X)
        D = np.concatenate(parts).reshape(-1, 128) if parts else np.zeros((0, 128), np.uint8)
        k = len(grid)
        return FeatureSet(
            D,
            np.tile(xy, (n, 1)),
            np.tile(size, n),
            (np.arange(n + 1) * k).astype(np.int64),
            self.descriptor,
        )

    def transform(self, X: Iterable) -> FeatureSet:
        """``X``: image arrays or paths (any size: each is resized to ``window`` x ``window``)."""
        self._validate()
        if self.batched and self.detector == "dense":
            return self.transform_batched(X)
        if self.n_jobs != 1:
            from joblib import Parallel, delayed

            X = list(X)
            one = clone(self).set_params(n_jobs=1)
            blocks = [X[s : s + 500] for s in range(0, len(X), 500)]
            if len(blocks) > 1:
                parts = Parallel(n_jobs=int(self.n_jobs))(delayed(one.transform)(b) for b in blocks)
                return FeatureSet.concatenate(parts)
        w = int(self.window)
        sift = cv2.SIFT_create(
            contrastThreshold=float(self.contrast_threshold),
            edgeThreshold=float(self.edge_threshold),
        )
        grid = self._grid() if self.detector == "dense" else None
        prepare = self._preparer()
        descs, xys, scales, counts = [], [], [], []
        for i, image in enumerate(X):
            img = prepare(i, image)
            if grid is not None:
                kps, d = sift.compute(img, grid)
            else:
                kps, d = sift.detectAndCompute(img, None)
            if d is None or not len(kps):
                counts.append(0)
                continue
            descs.append(np.clip(np.rint(d), 0, 255).astype(np.uint8))
            xys.append(np.array([kp.pt for kp in kps], np.float32).reshape(-1, 2) / w)
            scales.append(np.array([kp.size for kp in kps], np.float32))
            counts.append(len(kps))
        if descs:
            D, P, S = (
                np.concatenate(descs),
                np.clip(np.concatenate(xys), 0.0, np.nextafter(1.0, 0.0)),
                np.concatenate(scales),
            )
        else:
            D, P, S = (
                np.zeros((0, 128), np.uint8),
                np.zeros((0, 2), np.float32),
                np.zeros(0, np.float32),
            )
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return FeatureSet(D, P.astype(np.float32), S, offsets, self.descriptor)
