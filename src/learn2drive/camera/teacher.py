"""The laser teacher (thesis 5.4): ground removal, clustering into objects, a car / non-car
classifier of clusters, optional tracking over frames, and projection of the car boxes into the
calibrated camera.

The thesis used the boosted track classifier of Teichman et al. [84], trained on 13,000
hand-labelled tracks. Here the default is a geometric prior (a car is a ground-standing object of
car size and height), and :class:`ClusterClassifier` can instead be trained (gradient boosting on
the same shape and size features) from any labelled clusters, e.g. those inside KITTI's 3-D label
boxes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.ndimage import minimum_filter
from scipy.optimize import linear_sum_assignment
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.ensemble import GradientBoostingClassifier
from sklearn.linear_model import LinearRegression, RANSACRegressor
from sklearn.utils.validation import check_is_fitted

from learn2drive.camera._dbscan import dbscan_labels
from learn2drive.errors import DataFormatError, ParameterError

# ------------------------------------------------------------------------------------------ camera


@dataclasses.dataclass
class CameraModel:
    """``P`` (3 x 4) maps laser coordinates (homogeneous) to homogeneous pixels; ``size`` = (width,
    height)."""

    P: np.ndarray
    size: tuple[int, int]
    source: str = ""

    def __post_init__(self):
        P = np.asarray(self.P, np.float64)
        where = self.source or "camera calibration"
        if P.shape != (3, 4) or not np.isfinite(P).all():
            raise DataFormatError(
                where,
                f"the laser-to-image projection must be a finite 3 x 4 matrix, got "
                f"{P.shape if P.shape != (3, 4) else 'non-finite values'}",
            )
        if np.linalg.matrix_rank(P[:, :3]) < 3:
            raise DataFormatError(
                where,
                "the laser-to-image projection is degenerate (rank < 3): a damaged calibration",
            )
        if len(self.size) != 2 or min(self.size) < 1:
            raise DataFormatError(
                where, f"image size must be two positive numbers, got {self.size}"
            )
        self.P = P

    @classmethod
    def from_kitti(cls, calib, image_size: tuple[int, int], *, camera: int = 2) -> CameraModel:
        """From a KITTI object frame's :class:`learn2drive.io.kitti_calib.ObjectCalib` (P2 R0_rect
        Tr_velo_to_cam)."""
        return cls(
            np.asarray(calib.velo_to_image(camera), np.float64),
            (int(image_size[0]), int(image_size[1])),
            getattr(calib, "source", ""),
        )

    @classmethod
    def from_drive(
        cls, drive, *, camera: str = "cam_front", lidar: str = "lidar_top"
    ) -> CameraModel:
        """From a Drive with ``transforms`` lidar -> ego and camera -> ego and the camera's
        intrinsics ``K`` in its stream meta (the nuScenes reader). Missing pieces raise
        :class:`DataFormatError`."""
        source = drive.meta.get("source", drive.name)
        if camera not in drive:
            raise DataFormatError(
                source, f"no camera stream {camera!r}; streams: {', '.join(drive.streams)}"
            )
        stream = drive[camera]
        K = stream.meta.get("K")
        if K is None or np.shape(K) != (3, 3):
            raise DataFormatError(
                stream.source or source, f"camera {camera!r} has no 3 x 3 intrinsics 'K'"
            )
        missing = [f for f in (lidar, camera) if f not in drive.transforms]
        if missing:
            raise DataFormatError(
                source, f"calibration missing: no transform for {', '.join(missing)} -> ego"
            )
        if drive.transforms[lidar].parent != drive.transforms[camera].parent:
            raise DataFormatError(
                source, f"{lidar} and {camera} are not calibrated to the same frame"
            )
        lidar_to_cam = (
            np.linalg.inv(drive.transforms[camera].matrix) @ drive.transforms[lidar].matrix
        )
        image = stream[0]
        return cls(
            np.asarray(K, np.float64) @ lidar_to_cam[:3],
            (int(image.shape[1]), int(image.shape[0])),
            stream.source,
        )

    def project(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) and depth (N,) of laser points; depth <= 0 is behind the camera."""
        h = np.asarray(xyz, np.float64)[:, :3] @ self.P[:, :3].T + self.P[:, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            return h[:, :2] / h[:, 2:3], h[:, 2]

    def box_of(self, xyz: np.ndarray, *, min_depth: float = 0.5) -> np.ndarray | None:
        """The 2-D box (x0, y0, x1, y1) of points in front of the camera, clipped to the image; None
        when none are in front or the box falls outside the image."""
        uv, depth = self.project(xyz)
        uv = uv[depth > min_depth]
        if not len(uv):
            return None
        w, h = self.size
        x0, y0 = np.clip(uv.min(axis=0), 0, [w - 1, h - 1])
        x1, y1 = np.clip(uv.max(axis=0), 0, [w - 1, h - 1])
        return np.array([x0, y0, x1, y1]) if x1 > x0 and y1 > y0 else None


def box_iou(a, b) -> float:
    """Intersection over union of two (x0, y0, x1, y1) boxes."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


# ---------------------------------------------------------------------------------------- geometry


@dataclasses.dataclass
class GroundPlane:
    """z = a x + b y + c in the laser frame (z up), refined by a local ground height map: the lowest
    return within ``window`` m (a ``cell`` m grid), where there is one below the plane's guess + 0.5
    m. A single plane cannot follow a road that dips by a metre 60 m ahead (KITTI object frame
           1)."""

    coef: np.ndarray
    grid: np.ndarray | None = None  # local ground z per cell (nan: no estimate)
    origin: np.ndarray | None = None  # (x, y) of cell (0, 0)
    cell: float = 1.0

    def plane_z(self, xy: np.ndarray) -> np.ndarray:
        return xy[:, 0] * self.coef[0] + xy[:, 1] * self.coef[1] + self.coef[2]

    def ground_z(self, xy: np.ndarray) -> np.ndarray:
        """Ground height (m) under each (x, y)."""
        z = self.plane_z(xy)
        if self.grid is None:
            return z
        ij = np.floor((xy[:, :2] - self.origin) / self.cell).astype(np.int64)
        ok = (
            (ij >= 0).all(axis=1)
            & (ij[:, 0] < self.grid.shape[0])
            & (ij[:, 1] < self.grid.shape[1])
        )
        local = np.full(len(xy), np.nan)
        local[ok] = self.grid[ij[ok, 0], ij[ok, 1]]
        use = np.isfinite(local)
        z[use] = local[use]
        return z

    def height(self, xyz: np.ndarray) -> np.ndarray:
        """Height of each point above the ground (m)."""
        return xyz[:, 2] - self.ground_z(xyz[:, :2])


def local_ground(
    xyz: np.ndarray, plane: GroundPlane, *, cell: float = 1.0, window: float = 7.0
) -> GroundPlane:
    """Add the local ground height map to ``plane`` (see :class:`GroundPlane`)."""
    origin = xyz[:, :2].min(axis=0)
    ij = np.floor((xyz[:, :2] - origin) / cell).astype(np.int64)
    shape = tuple(ij.max(axis=0) + 1)
    low = np.full(shape, np.inf)
    np.minimum.at(low, (ij[:, 0], ij[:, 1]), xyz[:, 2])
    low = minimum_filter(low, size=max(1, int(round(window / cell))), mode="constant", cval=np.inf)
    centres = (
        np.stack(np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij"), -1).reshape(
            -1, 2
        )
        + 0.5
    ) * cell + origin
    guess = plane.plane_z(centres).reshape(shape)
    low[~(low < guess + 0.5)] = np.nan
    return GroundPlane(plane.coef, low, origin, cell)


def fit_ground(
    xyz: np.ndarray,
    *,
    sensor_height: float = 1.73,
    threshold: float = 0.15,
    max_range: float = 40.0,
    seed: int = 0,
    source: str = "point cloud",
) -> GroundPlane:
    """RANSAC plane through the low points near the car (``sensor_height``: laser above the road,
    1.73 m on the KITTI car, 1.84 m on nuScenes')."""
    xyz = np.asarray(xyz, np.float64)
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    low = xyz[(r < max_range) & (r > 2.0) & (xyz[:, 2] < -sensor_height + 1.0)]
    if len(low) < 50:
        raise DataFormatError(
            source,
            f"only {len(low)} of the {len(xyz)} points in view lie near the "
            "expected road height (50 needed): cannot find the ground",
        )
    model = RANSACRegressor(
        LinearRegression(), residual_threshold=threshold, max_trials=200, random_state=seed
    )
    model.fit(low[:, :2], low[:, 2])
    est = model.estimator_
    return local_ground(xyz, GroundPlane(np.array([est.coef_[0], est.coef_[1], est.intercept_])))


@dataclasses.dataclass
class Cluster:
    """One segmented object: its points (laser frame), height above ground of each, and features."""

    points: np.ndarray
    height: np.ndarray
    features: np.ndarray


#: Names of :func:`cluster_features`, in order.
FEATURE_NAMES = (
    "n_points",
    "range",
    "length",
    "width",
    "extent_z",
    "top",
    "bottom",
    "area",
    "density",
    "linearity",
    "planarity",
    "scatter",
    "aspect",
)


def cluster_features(points: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Shape and size features of a cluster (see :data:`FEATURE_NAMES`): oriented extent in the
    ground plane (principal axes), vertical extent, top / bottom height above ground, and the
    eigenvalue shape ratios of the 3-D scatter (linear, planar, volumetric)."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    evals2, evecs2 = np.linalg.eigh(np.cov(xy.T) if len(xy) > 2 else np.eye(2))
    proj = xy @ evecs2
    ext = proj.max(axis=0) - proj.min(axis=0)
    length, width = float(ext.max()), float(ext.min())
    ev = np.sort(np.linalg.eigvalsh(np.cov(points.T) if len(points) > 3 else np.eye(3)))[::-1]
    ev = np.maximum(ev, 1e-9)
    top, bottom = float(height.max()), float(height.min())
    area = max(length * width, 1e-3)
    rng = float(np.hypot(*points[:, :2].mean(axis=0)))
    return np.array(
        [
            len(points),
            rng,
            length,
            width,
            top - bottom,
            top,
            bottom,
            area,
            len(points) / area,
            (ev[0] - ev[1]) / ev[0],
            (ev[1] - ev[2]) / ev[0],
            ev[2] / ev[0],
            length / max(width, 0.05),
        ]
    )


def segment(
    xyz: np.ndarray,
    *,
    ground: GroundPlane | None = None,
    ground_margin: float = 0.2,
    max_height: float = 3.0,
    max_range: float = 80.0,
    eps: float = 0.6,
    min_points: int = 5,
    seed: int = 0,
    source: str = "point cloud",
) -> tuple[list[Cluster], GroundPlane]:
    """Remove the ground (points within ``ground_margin`` of the plane) and what is above
    ``max_height`` or beyond ``max_range``; cluster the rest with DBSCAN (``eps`` m,
    ``min_points``)."""
    if eps <= 0 or min_points < 1 or ground_margin < 0:
        raise ParameterError("eps must be positive, min_points >= 1 and ground_margin >= 0")
    xyz = np.asarray(xyz, np.float64)[:, :3]
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    ground = fit_ground(xyz, seed=seed, source=source) if ground is None else ground
    h = ground.height(xyz)
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    keep = (h > ground_margin) & (h < max_height) & (r < max_range) & (r > 2.5)
    pts, hk = xyz[keep], h[keep]
    if not len(pts):
        return [], ground
    return _dbscan(pts, hk, eps, min_points), ground


#: DBSCAN measures height differences at this fraction: a car's glass returns nothing, so its rings
#: of points are further apart vertically than horizontally.
Z_SCALE = 0.5


def _dbscan(pts: np.ndarray, height: np.ndarray, eps: float, min_points: int) -> list[Cluster]:
    labels = dbscan_labels(pts * [1.0, 1.0, Z_SCALE], eps, min_points)
    # Each cluster's points in scan order: a stable sort by label, cut where the label changes.
    order = np.argsort(labels, kind="stable")
    cuts = np.searchsorted(labels[order], np.arange(labels.max() + 2))
    clusters = []
    for lab in range(labels.max() + 1):
        idx = order[cuts[lab] : cuts[lab + 1]]
        clusters.append(Cluster(pts[idx], height[idx], cluster_features(pts[idx], height[idx])))
    return clusters


def split_oversized(
    clusters: list[Cluster],
    classifier,
    *,
    eps: float = 0.6,
    min_eps: float = 0.3,
    shrink: float = 0.75,
    min_points: int = 5,
) -> list[Cluster]:
    """Re-cluster, at a smaller ``eps``, the clusters that are not cars but larger or taller than
    any car (a parked car touching a hedge or a wall is one DBSCAN cluster at ``eps``); repeat down
    to ``min_eps``. Clusters that are cars, or car-sized, are kept as they are."""
    out, todo = [], [(c, eps) for c in clusters]
    while todo:
        c, e = todo.pop()
        too_big = classifier.oversized(c.features[None])[0] and not classifier.predict([c])[0]
        if not too_big or e * shrink < min_eps:
            out.append(c)
            continue
        todo.extend(
            (sub, e * shrink) for sub in _dbscan(c.points, c.height, e * shrink, min_points)
        )
    return out


# -------------------------------------------------------------------------------------- classifier


class ClusterClassifier(ClassifierMixin, BaseEstimator):
    """Car (1) / non-car (0) from :func:`cluster_features`.

    ``method="prior"`` (default, needs no fit): car-sized in the ground plane (longest side
    ``length_range``, shortest at most ``max_width``: a far car may show only its back), top
    ``top_range`` m above the ground, bottom within ``max_bottom`` of it, at least ``min_points``.
    Beyond ``far_range`` m the laser sees only a few rings of a car (9 points at 58 m in KITTI frame
    1): there the longest side need only be ``far_min_length`` and the top ``far_min_top``.
    ``method="boosting"``: gradient-boosted trees on the features, trained with :meth:`fit`.
    """

    def __init__(
        self,
        *,
        method: str = "prior",
        length_range=(1.2, 6.0),
        max_width: float = 2.6,
        top_range=(1.0, 2.1),
        max_bottom: float = 0.8,
        min_points: int = 8,
        far_range: float = 45.0,
        far_min_length: float = 0.5,
        far_min_top: float = 0.5,
        random_state: int = 0,
    ):
        self.far_range = far_range
        self.far_min_length = far_min_length
        self.far_min_top = far_min_top
        self.method = method
        self.length_range = length_range
        self.max_width = max_width
        self.top_range = top_range
        self.max_bottom = max_bottom
        self.min_points = min_points
        self.random_state = random_state

    def _features(self, X) -> np.ndarray:
        X = np.asarray([c.features if isinstance(c, Cluster) else c for c in X], np.float64)
        if X.ndim != 2 or X.shape[1] != len(FEATURE_NAMES):
            raise ParameterError(
                f"cluster features must have {len(FEATURE_NAMES)} "
                f"columns ({', '.join(FEATURE_NAMES)})"
            )
        return X

    def fit(self, X, y=None):
        if self.method not in ("prior", "boosting"):
            raise ParameterError(f"method must be 'prior' or 'boosting', not {self.method!r}")
        self.classes_ = np.array([0, 1])
        if self.method == "boosting":
            X, y = self._features(X), np.asarray(y, np.int64)
            if len(np.unique(y)) != 2:
                raise ParameterError(
                    "training the cluster classifier needs both car and non-car clusters"
                )
            self.model_ = GradientBoostingClassifier(
                n_estimators=100, max_depth=3, random_state=self.random_state
            ).fit(X, y)
        else:
            self.model_ = None
        return self

    def _prior(self, F: np.ndarray) -> np.ndarray:
        i = {n: k for k, n in enumerate(FEATURE_NAMES)}
        far = F[:, i["range"]] > self.far_range
        min_length = np.where(far, self.far_min_length, self.length_range[0])
        min_top = np.where(far, self.far_min_top, self.top_range[0])
        return (
            (F[:, i["length"]] >= min_length)
            & (F[:, i["length"]] <= self.length_range[1])
            & (F[:, i["width"]] <= self.max_width)
            & (F[:, i["top"]] >= min_top)
            & (F[:, i["top"]] <= self.top_range[1])
            & (F[:, i["bottom"]] <= self.max_bottom)
            & (F[:, i["n_points"]] >= self.min_points)
        ).astype(np.int64)

    def oversized(self, F) -> np.ndarray:
        """Whether clusters are longer, wider or taller than the prior's car (candidates for
        splitting)."""
        F = self._features(F)
        i = {n: k for k, n in enumerate(FEATURE_NAMES)}
        return (
            (F[:, i["length"]] > self.length_range[1])
            | (F[:, i["width"]] > self.max_width)
            | (F[:, i["top"]] > self.top_range[1])
        )

    def predict(self, X) -> np.ndarray:
        F = self._features(X)
        if self.method == "prior":
            return self._prior(F)
        check_is_fitted(self, "model_")
        return self.model_.predict(F)


# ---------------------------------------------------------------------------------------- tracking


def track(centroids_per_frame: list[np.ndarray], *, max_distance: float = 2.0) -> list[np.ndarray]:
    """Associate clusters frame to frame: Hungarian assignment on centroid distance (gated at
    ``max_distance`` m, after predicting each track at constant velocity). Returns, per frame, a
    track id for each cluster."""
    if max_distance <= 0:
        raise ParameterError("max_distance must be positive")
    ids_out, last, vel, next_id = [], {}, {}, 0
    for cents in centroids_per_frame:
        cents = np.asarray(cents, np.float64).reshape(
            -1, 2 if np.size(cents) and np.shape(cents)[-1] == 2 else 3
        )
        ids = np.full(len(cents), -1, np.int64)
        live = list(last)
        if live and len(cents):
            pred = np.array([last[t] + vel.get(t, 0.0) for t in live])
            cost = np.linalg.norm(pred[:, None, :] - cents[None], axis=2)
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                if cost[r, c] <= max_distance:
                    ids[c] = live[r]
        new_last = {}
        for c, tid in enumerate(ids):
            if tid < 0:
                tid = ids[c] = next_id
                next_id += 1
            elif tid in last:
                vel[tid] = cents[c] - last[tid]
            new_last[tid] = cents[c]
        last = new_last
        ids_out.append(ids)
    return ids_out


def vote_tracks(track_ids: list[np.ndarray], labels: list[np.ndarray]) -> list[np.ndarray]:
    """Classify whole tracks, as the thesis's teacher does: each cluster takes its track's majority
    label."""
    ids, labs = np.concatenate(track_ids), np.concatenate(labels)
    votes = {t: labs[ids == t].mean() >= 0.5 for t in np.unique(ids)}
    return [np.array([int(votes[t]) for t in frame], np.int64) for frame in track_ids]


# --------------------------------------------------------------------------------------- the
# teacher


@dataclasses.dataclass
class TeacherFrame:
    """The teacher's output for one frame: every cluster, its label, and the 2-D box of each cluster
    that projects into the image (None otherwise)."""

    clusters: list[Cluster]
    labels: np.ndarray
    boxes: list[np.ndarray | None]
    ground: GroundPlane

    @property
    def car_boxes(self) -> list[np.ndarray]:
        return [b for b, lab in zip(self.boxes, self.labels) if lab == 1 and b is not None]


#: KITTI's mean car size (l, w, h) in metres, the template a partly seen car is completed to.
CAR_TEMPLATE = (3.9, 1.6, 1.55)


def cluster_box(
    cluster: Cluster,
    camera: CameraModel,
    *,
    complete: bool = False,
    template: tuple[float, float, float] = CAR_TEMPLATE,
) -> np.ndarray | None:
    """Project a cluster into the image: its points, extended down to the ground beneath them (the
    lowest part of an object goes with the ground). With ``complete`` (for cars) the footprint is
    grown to at least the template's length and width *away from the sensor* (the far side is hidden
    from the laser) and the top raised to at least the template's height: a car seen by 9 laser
    points at 58 m still gets a car-sized box."""
    pts = cluster.points
    ground_z = pts[:, 2] - cluster.height
    feet = pts.copy()
    feet[:, 2] = ground_z
    if not complete:
        return camera.box_of(np.concatenate([pts, feet]))
    xy = pts[:, :2]
    centre = xy.mean(axis=0)
    if len(xy) > 2:
        _, vecs = np.linalg.eigh(np.cov((xy - centre).T))
        axes = vecs[:, ::-1].T  # long axis first
    else:
        axes = np.eye(2)
    local = (xy - centre) @ axes.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    if hi[0] - lo[0] < 1.2 * template[1]:
        # only one face seen (the back or front): the car's length runs along the axis nearer the
        # ray
        ray = centre / max(np.linalg.norm(centre), 1e-9)
        if abs(axes[1] @ ray) > abs(axes[0] @ ray):
            axes, lo, hi = axes[::-1], lo[::-1], hi[::-1]
    away = centre @ axes.T  # the sensor is at the origin: grow along +away, keep the seen faces
    for k, need in enumerate(template[:2]):
        short = need - (hi[k] - lo[k])
        if short > 0:
            if away[k] >= 0:
                hi[k] += short
            else:
                lo[k] -= short
    corners = np.array([[a, b] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])]) @ axes + centre
    base = float(np.median(ground_z))
    top = max(float(pts[:, 2].max()), base + template[2])
    box3d = np.array([[x, y, z] for x, y in corners for z in (base, top)])
    return camera.box_of(box3d)


#: No laser return is further (m); a larger or infinite coordinate is a damaged point. (NaN marks a
#: point without a return in some formats and is left out.)
MAX_RANGE = 10_000.0


def teach_frame(
    xyz: np.ndarray,
    camera: CameraModel,
    *,
    classifier: ClusterClassifier | None = None,
    seed: int = 0,
    source: str = "point cloud",
    **segment_options,
) -> TeacherFrame:
    """Run the laser teacher on one scan (``source`` names it in errors): keep the points the camera
    sees, segment, classify, project."""
    xyz = np.asarray(xyz, np.float64)
    if xyz.ndim != 2 or xyz.shape[1] < 3:
        raise DataFormatError(source, f"points must be N x 3 (x, y, z), got shape {xyz.shape}")
    xyz = xyz[:, :3]
    with np.errstate(invalid="ignore"):
        bad = (np.abs(xyz) > MAX_RANGE).any(axis=1) | np.isinf(xyz).any(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataFormatError(
            source,
            f"impossible laser point {xyz[i].tolist()} (beyond {MAX_RANGE:g} m)",
            where=f"point {i}",
        )
    uv, depth = camera.project(xyz)
    w, h = camera.size
    seen = (
        (depth > 1.0)
        & (uv[:, 0] >= -50)
        & (uv[:, 0] < w + 50)
        & (uv[:, 1] >= -50)
        & (uv[:, 1] < h + 50)
    )
    if not len(xyz):
        raise DataFormatError(source, "the scan holds no points")
    if not seen.any():
        raise DataFormatError(
            source,
            f"none of its {len(xyz)} points is in the camera's view: a damaged scan or calibration",
        )
    clusters, ground = segment(xyz[seen], seed=seed, source=source, **segment_options)
    clf = classifier if classifier is not None else ClusterClassifier().fit(None)
    clusters = split_oversized(
        clusters,
        clf,
        eps=segment_options.get("eps", 0.6),
        min_points=segment_options.get("min_points", 5),
    )
    labels = clf.predict(clusters) if clusters else np.zeros(0, np.int64)
    return TeacherFrame(
        clusters,
        labels,
        [cluster_box(c, camera, complete=bool(lab)) for c, lab in zip(clusters, labels)],
        ground,
    )


def kitti_cluster_labels(
    clusters: list[Cluster], boxes, calib, *, min_fraction: float = 0.5
) -> np.ndarray:
    """Training labels for :class:`ClusterClassifier` from KITTI 3-D labels: 1 when at least
    ``min_fraction`` of a cluster's points are inside a Car / Van box."""
    from learn2drive.io.kitti_calib import points_in_box

    cars = [b for b in boxes if b.label in ("Car", "Van") and b.size is not None]
    out = np.zeros(len(clusters), np.int64)
    for i, c in enumerate(clusters):
        inside = np.zeros(len(c.points), bool)
        for b in cars:
            inside |= points_in_box(c.points, b, calib)
        out[i] = int(inside.mean() >= min_fraction)
    return out
