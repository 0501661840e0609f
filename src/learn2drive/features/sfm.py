"""Structure-from-motion ground truth of the endoscopy sequence, and the patch-set check against it.

The reconstruction (``motion.yaml`` camera-to-world poses, per-view intrinsics, ``structure.ply``,
``view_indexes_per_point``) says where each frame's camera was. A tracked patch set is one physical
point when a single 3-D point, triangulated from its views with those cameras, projects within a
few pixels of every view.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.features.patchsets import PatchSets, crop_patches, inside_region, valid_region


@dataclass(frozen=True)
class Reconstruction:
    """Cameras keyed by frame id: world-to-camera rotation (F, 3, 3), camera centres (F, 3), K (F,
    3, 3)."""

    frame_ids: np.ndarray
    R_wc: np.ndarray
    centres: np.ndarray
    K: np.ndarray
    points: np.ndarray  # (M, 3) SfM structure
    point_views: list[np.ndarray]  # frame ids that observe each point
    source: str = "reconstruction"  # the sequence folder, named in errors

    def index(self, frame_ids) -> np.ndarray:
        """Camera index of each frame id (KeyError-free: raises DataFormatError for unknown ids)."""
        pos = np.searchsorted(self.frame_ids, frame_ids)
        pos = np.clip(pos, 0, len(self.frame_ids) - 1)
        bad = self.frame_ids[pos] != np.asarray(frame_ids)
        if bad.any():
            raise DataFormatError(
                self.source,
                f"no camera for frame ids {np.asarray(frame_ids)[bad][:5]} "
                "(patch sets from another sequence?)",
            )
        return pos

    def project(self, X: np.ndarray, cams: np.ndarray) -> np.ndarray:
        """Pixel positions (N, 2) of world points X (N, 3) in cameras ``cams`` (N,); NaN behind the
        camera."""
        x = np.einsum("nij,nj->ni", self.R_wc[cams], X - self.centres[cams])
        uv = np.einsum("nij,nj->ni", self.K[cams], x)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = uv[:, :2] / uv[:, 2:3]
        out[x[:, 2] <= 0] = np.nan
        return out


def _quat_to_R(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def load_reconstruction(folder) -> Reconstruction:
    """Read the sequence folder's SfM files (see its SOURCE.txt); intrinsics are for the frames as
    stored."""
    folder = Path(folder)
    try:
        motion = (folder / "motion.yaml").read_text()
        ids = np.loadtxt(folder / "visible_view_indexes", dtype=np.int64, ndmin=1)
        intr = np.loadtxt(folder / "camera_intrinsics_per_view", ndmin=1).reshape(-1, 3)
        views_raw = np.loadtxt(folder / "view_indexes_per_point", dtype=np.int64, ndmin=1)
        ply = (folder / "structure.ply").read_text().splitlines()
    except (OSError, ValueError) as exc:
        raise DataFormatError(folder, f"cannot read the reconstruction: {exc}") from exc
    num = r"(-?[\d.]+(?:[eE][-+]?\d+)?)"
    pos = re.findall(rf"position:\s*x:\s*{num}\s*y:\s*{num}\s*z:\s*{num}", motion)
    ori = re.findall(rf"orientation:\s*x:\s*{num}\s*y:\s*{num}\s*z:\s*{num}\s*w:\s*{num}", motion)
    if not (len(pos) == len(ori) == len(ids) == len(intr)) or not len(ids):
        raise DataFormatError(
            folder / "motion.yaml",
            f"{len(pos)} positions, {len(ori)} orientations, "
            f"{len(ids)} view ids, {len(intr)} intrinsics: counts "
            "differ or are zero",
        )
    try:
        pos, ori = np.array(pos, float), np.array(ori, float)
    except ValueError as exc:
        raise DataFormatError(folder / "motion.yaml", f"a pose is not a number: {exc}") from None
    _finite(folder / "motion.yaml", "pose", np.hstack([pos, ori]))
    _finite(folder / "camera_intrinsics_per_view", "intrinsics", intr)
    norms = np.linalg.norm(ori, axis=1)
    if not (norms > 1e-6).all():
        raise DataFormatError(
            folder / "motion.yaml",
            "zero orientation quaternion",
            where=f"view {int(np.flatnonzero(norms <= 1e-6)[0])}",
        )
    R_cw = np.stack([_quat_to_R(o) for o in ori])
    K = np.zeros((len(ids), 3, 3))
    K[:, 0, 0] = K[:, 1, 1] = intr[:, 0]
    K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = intr[:, 1], intr[:, 2], 1.0
    try:
        n_vertex = int(next(line.split()[-1] for line in ply if line.startswith("element vertex")))
        start = ply.index("end_header") + 1
    except (StopIteration, ValueError) as exc:
        raise DataFormatError(folder / "structure.ply", "no vertex count or end_header") from exc
    rows = [line.split()[:3] for line in ply[start : start + n_vertex]]
    try:
        points = np.array(rows, float).reshape(n_vertex, 3)
    except ValueError:
        raise DataFormatError(
            folder / "structure.ply",
            f"the header lists {n_vertex} vertices; {len(rows)} lines follow, not all of 3 numbers",
        ) from None
    _finite(folder / "structure.ply", "vertex", points)
    splits = np.flatnonzero(views_raw == -1)
    point_views = np.split(views_raw, splits)[1:]
    point_views = [v[1:] for v in point_views]
    if len(point_views) != n_vertex:
        raise DataFormatError(
            folder / "view_indexes_per_point", f"{len(point_views)} points, ply has {n_vertex}"
        )
    order = np.argsort(ids)
    return Reconstruction(
        ids[order],
        np.transpose(R_cw, (0, 2, 1))[order],
        pos[order],
        K[order],
        points,
        point_views,
        str(folder),
    )


def _finite(path, what: str, rows: np.ndarray) -> None:
    bad = ~np.isfinite(rows).reshape(len(rows), -1).all(axis=1)
    if bad.any():
        raise DataFormatError(
            path, f"non-finite {what}", where=f"row {int(np.flatnonzero(bad)[0])}"
        )


def triangulate(rec: Reconstruction, cams: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Least-squares (DLT) 3-D point seen at pixels ``xy`` (n, 2) by cameras ``cams`` (n,)."""
    P = np.einsum(
        "nij,njk->nik",
        rec.K[cams],
        np.concatenate(
            [
                rec.R_wc[cams],
                -np.einsum("nij,nj->ni", rec.R_wc[cams], rec.centres[cams])[:, :, None],
            ],
            2,
        ),
    )
    A = np.concatenate([xy[:, 0, None] * P[:, 2] - P[:, 0], xy[:, 1, None] * P[:, 2] - P[:, 1]])
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    X = np.linalg.svd(A)[2][-1]
    return X[:3] / X[3]


@dataclass
class SfmAgreement:
    """Per checked set: views, worst and median reprojection error (px), parallax (rad)."""

    sets: np.ndarray
    views: np.ndarray
    max_error: np.ndarray
    median_error: np.ndarray
    parallax: np.ndarray
    tolerance: float
    min_parallax: float

    def fraction(self, *, min_parallax: float | None = None) -> float:
        """Fraction of sets whose every view is within ``tolerance`` px of one 3-D point's
        projection."""
        sel = self.parallax >= (self.min_parallax if min_parallax is None else min_parallax)
        return float((self.max_error[sel] <= self.tolerance).mean()) if sel.any() else float("nan")

    def summary(self) -> dict:
        wide = self.parallax >= self.min_parallax
        return {
            "sets_checked": int(len(self.sets)),
            "tolerance_px": self.tolerance,
            "fraction_within_tolerance": self.fraction(min_parallax=0.0),
            "min_parallax_deg": float(np.degrees(self.min_parallax)),
            "sets_with_parallax": int(wide.sum()),
            "fraction_within_tolerance_with_parallax": self.fraction(),
            "fraction_median_view_within_tolerance": float(
                (self.median_error <= self.tolerance).mean()
            ),
            "median_max_error_px": float(np.nanmedian(self.max_error)),
            "median_views": float(np.median(self.views)),
            "fraction_by_views": {
                f"{lo}-{hi - 1}": float((self.max_error[sel] <= self.tolerance).mean())
                for lo, hi in ((5, 10), (10, 20), (20, 50), (50, 10**6))
                if (sel := (self.views >= lo) & (self.views < hi)).any()
            },
        }


def check_patch_sets(
    sets,
    rec: Reconstruction,
    *,
    tolerance: float = 3.0,
    min_views: int = 5,
    min_parallax_deg: float = 2.0,
) -> SfmAgreement:
    """Triangulate every set with at least ``min_views`` views from the SfM cameras; report
    reprojection."""
    if tolerance <= 0 or min_views < 2:
        raise ParameterError(
            f"tolerance must be > 0 and min_views >= 2 (got {tolerance}, {min_views})"
        )
    rows = []
    for sid, m in enumerate(sets.set_members()):
        if len(m) < min_views:
            continue
        cams = rec.index(sets.frame_ids[m])
        xy = sets.xy[m].astype(float)
        X = triangulate(rec, cams, xy)
        err = np.linalg.norm(rec.project(np.repeat(X[None], len(m), 0), cams) - xy, axis=1)
        err = np.where(np.isnan(err), np.inf, err)
        rays = X[None] - rec.centres[cams]
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        parallax = float(np.arccos(np.clip(rays @ rays.T, -1, 1)).max())
        rows.append((sid, len(m), err.max(), np.median(err), parallax))
    if not rows:
        raise ParameterError(f"no patch set has {min_views} views")
    a = np.array(rows, float)
    return SfmAgreement(
        a[:, 0].astype(int),
        a[:, 1].astype(int),
        a[:, 2],
        a[:, 3],
        a[:, 4],
        tolerance,
        float(np.radians(min_parallax_deg)),
    )


def point_patch_sets(
    folder,
    rec: Reconstruction,
    mask: np.ndarray,
    *,
    per_set: int = 20,
    patch_size: int = 32,
    min_views: int = 10,
    extend: int = 60,
) -> PatchSets:
    """Ground-truth patch sets for 20-way correspondence, views far apart in time and viewpoint.

    For every SfM point matched in at least ``min_views`` frames: its projection (SfM poses) in
    every frame from ``extend`` frames before the first of them to ``extend`` after the last
    where it lies in front of the camera and its patch inside the image and ``mask``; of those,
    ``per_set`` frames spread evenly from first to last. A tracker links neighbouring frames,
    whose views are nearly the same (every parameter choice then solves the task); these are
    seconds apart."""
    folder = Path(folder)
    if per_set < 2 or min_views < 1 or extend < 0:
        raise ParameterError(
            f"point_patch_sets: need per_set >= 2, min_views >= 1, extend >= 0 "
            f"(got {per_set}, {min_views}, {extend})"
        )
    files = {int(p.stem): p for p in folder.glob("*.jpg") if p.stem.isdigit()}
    cams_all = np.flatnonzero(np.isin(rec.frame_ids, list(files)))
    valid = valid_region(mask.shape, patch_size, mask)
    picks = []  # (point, frame id, x, y)
    for pid, views in enumerate(rec.point_views):
        if len(views) < min_views:
            continue
        fid = rec.frame_ids[cams_all]
        cams = cams_all[(fid >= views.min() - extend) & (fid <= views.max() + extend)]
        xy = rec.project(np.repeat(rec.points[pid][None], len(cams), 0), cams)
        ok = np.isfinite(xy).all(1)
        ok[ok] = inside_region(valid, xy[ok])
        cams, xy = cams[ok], xy[ok]
        if len(cams) < per_set:
            continue
        take = np.unique(np.rint(np.linspace(0, len(cams) - 1, per_set)).astype(int))
        picks += [(pid, int(rec.frame_ids[cams[i]]), *xy[i]) for i in take]
    if not picks:
        raise ParameterError(f"no SfM point of {folder} has {per_set} views inside the mask")
    table = np.array(picks, float)
    table = table[np.lexsort((table[:, 0], table[:, 1]))]  # by frame: each image read once
    patches = np.empty((len(table), patch_size, patch_size, 3), np.uint8)
    for f in np.unique(table[:, 1]).astype(int):
        rows = np.flatnonzero(table[:, 1] == f)
        img = cv2.imread(str(files[f]), cv2.IMREAD_COLOR)
        if img is None:
            raise DataFormatError(files[f], "cannot decode image")
        patches[rows] = crop_patches(img, table[rows, 2:4], patch_size)
    points, set_ids = np.unique(table[:, 0], return_inverse=True)
    return PatchSets(
        patches,
        set_ids.astype(np.int32),
        table[:, 1].astype(np.int64),
        table[:, 2:4].astype(np.float32),
        source=str(folder),
        params={
            "per_set": per_set,
            "patch_size": patch_size,
            "min_views": min_views,
            "extend": extend,
        },
        stats={"points": points.astype(int).tolist()},
    )


def near_any(sets: PatchSets, others: PatchSets, radius: float) -> np.ndarray:
    """Set ids of ``sets`` with a view within ``radius`` px of a view of ``others`` in the same
    frame (to keep the evaluation's physical points out of the optimisation)."""
    hit = np.zeros(sets.n_sets, bool)
    for f in np.intersect1d(sets.frame_ids, others.frame_ids):
        a = np.flatnonzero(sets.frame_ids == f)
        b = others.xy[others.frame_ids == f]
        d = np.abs(sets.xy[a][:, None, :] - b[None]).max(-1)
        hit[sets.set_ids[a[(d <= radius).any(1)]]] = True
    return np.flatnonzero(hit)
