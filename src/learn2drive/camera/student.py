"""The camera student as one scikit-learn Pipeline: image windows -> car (1) / non-car (0).

Its steps are ``descriptors`` (:class:`~learn2drive.camera.descriptors.DescriptorExtractor`),
``codebook`` (:class:`~learn2drive.camera.codebook.Codebook`), ``coding``
(:class:`~learn2drive.camera.coding.PyramidCoder`) and ``classifier``.
:meth:`StudentConfig.pipeline <learn2drive.camera.experiments.StudentConfig.pipeline>` builds it;
``camera train`` fits and saves it, ``camera predict``, the experiments and the shard jobs call its
``predict`` / ``decision_function``.
"""

from __future__ import annotations

import numpy as np
from sklearn.pipeline import Pipeline

from learn2drive.errors import ParameterError


class StudentPipeline(Pipeline):
    """A Pipeline whose first step makes the training set in :meth:`fit`.

    ``fit(windows, labels)`` hands the windows to the descriptor step's ``fit_resample``, which adds
    the mirror images (``descriptors__train_mirror``) and the reframed copies
    (``descriptors__train_reframe_seed``) and drops every window without keypoints with
    its label (thesis 5.6.2), then fits the codebook, coding and classifier on what is left. Windows
    are image arrays (gray or RGB, any size) or image paths. ``predict`` / ``decision_function`` /
    ``predict_proba`` give one value per window they are given, as any Pipeline: a window without
    keypoints is coded as the empty histogram (all zeros) and classified as such.

    Fitted attributes (beyond the steps'): ``n_windows_fit_`` (training windows after the mirror
    images and the drop) and ``n_dropped_`` (windows dropped for having no keypoints).
    """

    def fit(self, X, y=None, **params):
        if y is None:
            raise ParameterError("a camera student is fitted on windows and their labels (y)")
        X = list(X)
        first = self.steps[0][1]
        feats, y = first.fit(X).fit_resample(X, y)
        rest = Pipeline(self.steps[1:], memory=self.memory, verbose=self.verbose)
        rest.fit(feats, y, **params)
        self.steps[1:] = rest.steps  # the fitted steps (clones of them when ``memory`` is set)
        self.n_windows_fit_ = len(y)
        copies = 1 + bool(first.train_mirror) + (first.train_reframe_seed is not None)
        self.n_dropped_ = len(X) * copies - len(y)
        return self

    @property
    def score_kind(self) -> str:
        """What :meth:`car_score` returns: ``"decision_function"`` (> 0: car) or, for a classifier
        without one (forest, kNN), ``"predict_proba"`` (the probability of car, > 0.5: car)."""
        return "decision_function" if hasattr(self, "decision_function") else "predict_proba"

    def car_score(self, X):
        """One score per window (:attr:`score_kind`), OpenCV's descriptors window by window."""
        if self.score_kind == "decision_function":
            return self.decision_function(X)
        return self.predict_proba(X)[:, list(self.classes_).index(1)]

    def car_score_batched(self, X) -> np.ndarray:
        """:meth:`car_score` over all windows at once, the dense descriptors by
        :meth:`~learn2drive.camera.descriptors.DescriptorExtractor.transform_batched` (BLAS
        products over the windows, not OpenCV window by window): the same scores up to float32
        rounding, some 50 times faster. What ``camera predict`` and the detector use."""
        feats = self.steps[0][1].transform_batched(X)
        rest = self[1:]
        if self.score_kind == "decision_function":
            return np.asarray(rest.decision_function(feats), np.float64)
        return np.asarray(rest.predict_proba(feats)[:, list(self.classes_).index(1)], np.float64)

    def car_label(self, scores) -> np.ndarray:
        """The label (1 car, 0 non-car) of each score of :meth:`car_score`: what ``predict``
        gives (decision > 0, or probability of car > 0.5)."""
        cut = 0.0 if self.score_kind == "decision_function" else 0.5
        return (np.asarray(scores) > cut).astype(np.int64)
