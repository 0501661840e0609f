"""The k-means codebook (thesis 5.5.2, eqs. 5.1-5.3), fast on millions of descriptors.

scikit-learn's MiniBatchKMeans stands in for the thesis's batch EM k-means: same objective (5.1),
but each step uses a random batch, so a codebook of K = 1000 over a million descriptors takes
seconds, not hours. ``max_descriptors`` caps how many descriptors (drawn with ``random_state``) the
centres are fitted on. ``mirror=True`` makes the codebook closed under the left-right mirror of
the descriptor (:data:`~learn2drive.camera.descriptors.MIRROR_BINS`): half the centres are fitted on
the drawn descriptors and their mirror images, the other half are those centres mirrored. A mirrored
descriptor's distances to such a codebook are its original's in another order, so a mirror-symmetric
coder (:class:`~learn2drive.camera.pooling.MirrorPyramidCoder`) codes each descriptor once.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.cluster import MiniBatchKMeans
from sklearn.utils.validation import check_is_fitted

from learn2drive.camera.coding import CodebookView
from learn2drive.camera.descriptors import MIRROR_BINS, FeatureSet
from learn2drive.errors import ParameterError

#: The thesis's codebook sizes (Table 5.1, fig. 5.7).
THESIS_K = (100, 1000, 5000)


class Codebook(TransformerMixin, BaseEstimator):
    """:class:`FeatureSet` -> :class:`CodebookView` (the features with the fitted centres).

    Fitted attributes: ``cluster_centers_`` (K, 128) float32, ``n_descriptors_fit_``, ``inertia_``.
    With ``mirror``, centre ``j + K / 2`` is centre ``j`` mirrored (K must be even).
    """

    def __init__(
        self,
        *,
        n_clusters: int = 1000,
        max_descriptors: int | None = 1_000_000,
        batch_size: int = 8192,
        max_iter: int = 20,
        random_state: int = 0,
        mirror: bool = False,
    ):
        self.n_clusters = n_clusters
        self.max_descriptors = max_descriptors
        self.batch_size = batch_size
        self.max_iter = max_iter
        self.random_state = random_state
        self.mirror = mirror

    def _validate(self) -> None:
        if int(self.n_clusters) < 1:
            raise ParameterError(f"n_clusters must be >= 1, got {self.n_clusters}")
        if self.max_descriptors is not None and int(self.max_descriptors) < int(self.n_clusters):
            raise ParameterError(
                f"max_descriptors ({self.max_descriptors}) must "
                f"be at least n_clusters ({self.n_clusters})"
            )
        if int(self.batch_size) < 1 or int(self.max_iter) < 1:
            raise ParameterError("batch_size and max_iter must be >= 1")
        if self.mirror and int(self.n_clusters) % 2:
            raise ParameterError(
                f"a mirror-closed codebook needs an even n_clusters, got {self.n_clusters}"
            )

    def fit(self, X: FeatureSet, y=None):
        self._validate()
        if not isinstance(X, FeatureSet):
            raise ParameterError(
                "Codebook.fit needs a FeatureSet (the output of DescriptorExtractor)"
            )
        n, k = len(X.descriptors), int(self.n_clusters)
        if n < k:
            raise ParameterError(f"{n} descriptors cannot make a codebook of {k} centres")
        rng = np.random.default_rng(self.random_state)
        # mirror-closed: half the draw, each descriptor with its mirror image (as many in all)
        n_draw = (
            int(self.max_descriptors) // (2 if self.mirror else 1) if self.max_descriptors else n
        )
        rows = np.sort(rng.choice(n, n_draw, replace=False)) if n > n_draw else slice(None)
        # float64 on purpose: scikit-learn's k-means++ on float32 takes an "upcast" distance path
        # that is orders of magnitude slower (minutes instead of seconds for K = 1000 here)
        drawn = X.descriptors[rows]
        if self.mirror:
            drawn = np.concatenate([drawn, drawn[:, MIRROR_BINS]])
            k //= 2
        data = (
            FeatureSet(
                drawn,
                np.zeros((len(drawn), 2), np.float32),
                np.zeros(len(drawn), np.float32),
                np.array([0, len(drawn)]),
                X.kind,
            )
            .float_descriptors()
            .astype(np.float64)
        )
        km = MiniBatchKMeans(
            n_clusters=k,
            batch_size=max(int(self.batch_size), 3 * k // 2),
            max_iter=int(self.max_iter),
            n_init=1,
            init="k-means++",
            init_size=min(len(data), 3 * k + 3 * int(self.batch_size)),
            random_state=int(self.random_state),
            compute_labels=False,
            reassignment_ratio=0.01,
        )
        km.fit(data)
        centres = km.cluster_centers_.astype(np.float32)
        if self.mirror:
            centres = np.concatenate([centres, centres[:, MIRROR_BINS]])
        self.cluster_centers_ = centres
        self.n_descriptors_fit_ = len(data)
        self.inertia_ = (
            float(km.inertia_) if getattr(km, "inertia_", None) is not None else float("nan")
        )
        return self

    def transform(self, X: FeatureSet) -> CodebookView:
        check_is_fitted(self, "cluster_centers_")
        if not isinstance(X, FeatureSet):
            raise ParameterError(
                "Codebook.transform needs a FeatureSet (the output of DescriptorExtractor)"
            )
        return CodebookView(X, self.cluster_centers_)

    def nearest_descriptors(self, X: FeatureSet) -> np.ndarray:
        """For each centre, the row of the descriptor in ``X`` closest to it (fig. 5.4)."""
        check_is_fitted(self, "cluster_centers_")
        d = X.float_descriptors()
        c = self.cluster_centers_
        best = np.full(len(c), np.inf, np.float32)
        arg = np.zeros(len(c), np.int64)
        for s in range(0, len(d), 65536):
            blk = d[s : s + 65536]
            d2 = (
                np.einsum("ij,ij->i", blk, blk)[:, None]
                - 2.0 * blk @ c.T
                + np.einsum("ij,ij->i", c, c)[None]
            )
            i = d2.argmin(axis=0)
            v = d2[i, np.arange(len(c))]
            better = v < best
            best[better], arg[better] = v[better], i[better] + s
        return arg
