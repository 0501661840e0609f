"""Mirror-symmetric pyramid pooling: image vectors that do not change when the window is mirrored.

A car seen from the rear-left is, mirrored, a car seen from the rear-right. The mirrored training
crops teach a classifier that only approximately; :class:`MirrorPyramidCoder` makes it exact in the
vector itself: it pools the window's descriptors into the pyramid (:class:`.PyramidCoder`) and
the same descriptors mirrored (:meth:`.FeatureSet.mirrored`: the left-right mirror image's
descriptors on the upright dense grid, whose level-1 cells are the left-right swapped ones), and
takes the mean of the two normalised histograms. A window and its mirror image get the same
vector, so a student with this coder needs no mirrored training crops (they would be copies).
"""

from __future__ import annotations

import numpy as np

from learn2drive.camera.coding import CodebookView, PyramidCoder
from learn2drive.errors import ParameterError


class MirrorPyramidCoder(PyramidCoder):
    """:class:`.PyramidCoder` whose vector is the mean of the window's and its mirror image's
    normalised pyramid histograms, then raised to ``power``: left-right invariant. Twice the coding
    work of :class:`.PyramidCoder`; the same parameters and output shape. Exact for upright
    descriptors (the dense grid), which is the only detector it is built for
    (:class:`~learn2drive.camera.experiments.StudentConfig` refuses ``symmetric`` with another)."""

    def transform(self, X: CodebookView) -> np.ndarray:
        if not isinstance(X, CodebookView):
            raise ParameterError(
                "MirrorPyramidCoder needs the output of a fitted Codebook (a CodebookView)"
            )
        plain = PyramidCoder(**{**self.get_params(), "power": 1.0})
        self._validate()
        out = plain.transform(X)
        out += plain.transform(CodebookView(X.features.mirrored(), X.centers))
        out *= np.float32(0.5)
        if self.power != 1:
            np.power(out, np.float32(self.power), out=out)
        return out
