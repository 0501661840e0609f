"""Issue 23's cost targets: the faster coding kernel and RootSIFT give the same numbers bit for bit,
and a mirror-closed codebook lets the mirror-symmetric coder code each descriptor once with the
vectors of coding the mirror images (to float32 rounding)."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from learn2drive.camera.codebook import Codebook
from learn2drive.camera.coding import CodebookView, PyramidCoder, _pool_chunk, descriptor_codes
from learn2drive.camera.descriptors import MIRROR_BINS, DescriptorExtractor, FeatureSet
from learn2drive.camera.experiments import StudentConfig
from learn2drive.camera.pooling import MirrorPyramidCoder, mirror_permutation
from learn2drive.errors import ParameterError
from tests.camera.synthetic import textured_crop


@numba.njit(cache=False)
def _one_at_a_time(dots, xx, cc, cells, out, triangle, beta):
    """The kernel as it was before issue 23's cost work: one descriptor at a time."""
    m, k = dots.shape
    c = np.empty(k, np.float32)
    for i in range(m):
        total = 0.0
        for j in range(k):
            d2 = xx[i] + cc[j] - 2.0 * dots[i, j]
            v = np.sqrt(d2) if d2 > 0.0 else 0.0
            c[j] = v
            total += v
        if triangle:
            mean = total / k
            for j in range(k):
                v = mean - c[j]
                c[j] = v if v > 0.0 else 0.0
        else:
            for j in range(k):
                c[j] = np.exp(-beta * c[j])
        for level in range(cells.shape[1]):
            row = cells[i, level]
            for j in range(k):
                out[row, j] += c[j]


@pytest.mark.parametrize("m", [1, 4, 4099])
@pytest.mark.parametrize("triangle", [True, False])
def test_coding_kernel_equals_the_one_at_a_time_loop_bit_for_bit(m, triangle):
    rng = np.random.default_rng(m)
    centres = rng.random((301, 128), dtype=np.float32)
    d = rng.random((m, 128), dtype=np.float32)
    d[0] = centres[7]  # an exact hit: a zero (or rounded negative) distance
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    cells = np.stack([np.arange(m) // 40 * 5, np.arange(m) // 40 * 5 + 1 + np.arange(m) % 4], 1)
    args = (d @ centres.T, np.einsum("ij,ij->i", d, d), np.einsum("ij,ij->i", centres, centres))
    ours, ref = (np.zeros((cells.max() + 1, 301), np.float32) for _ in range(2))
    _pool_chunk(*args, cells, ours, triangle, 0.7)
    _one_at_a_time(*args, cells, ref, triangle, 0.7)
    np.testing.assert_array_equal(ours, ref)
    assert ours.any()


def test_fused_rootsift_equals_numpy_bit_for_bit():
    rng = np.random.default_rng(0)
    raw = rng.integers(0, 256, (3000, 128)).astype(np.uint8)
    raw[::7, :100] = 0
    raw[3] = 0  # an all-zero descriptor stays 0
    raw[5] = 255
    feats = FeatureSet(
        raw,
        np.zeros((3000, 2), np.float32),
        np.ones(3000, np.float32),
        np.array([0, 3000]),
        "rootsift",
    )
    d = raw.astype(np.float32)
    numpy_way = np.sqrt(d / np.maximum(d.sum(axis=1, keepdims=True), 1e-12), dtype=np.float32)
    np.testing.assert_array_equal(feats.float_descriptors(), numpy_way)
    np.testing.assert_array_equal(feats.float_descriptors(slice(10, 2000)), numpy_way[10:2000])
    assert not feats.float_descriptors()[3].any()


def _features(n=6):
    imgs = [textured_crop(s) for s in range(n)]
    imgs[1][:, :20] = 15  # its left side dark: its mirror image differs from it
    return DescriptorExtractor(sizes=(3.0, 8.0)).transform(imgs)


def test_mirror_closed_codebook_codes_a_mirrored_descriptor_as_its_own_permuted():
    feats = _features()
    book = Codebook(n_clusters=16, max_descriptors=600, random_state=0, mirror=True).fit(feats)
    c = book.cluster_centers_
    assert c.shape == (16, 128) and c.dtype == np.float32
    np.testing.assert_array_equal(c[8:], c[:8][:, MIRROR_BINS])
    assert book.n_descriptors_fit_ == 600  # 300 of the 768 drawn, and their mirror images
    swap = (np.arange(16) + 8) % 16
    own = descriptor_codes(feats.float_descriptors(), c)
    mirrored = descriptor_codes(feats.mirrored().float_descriptors(), c)
    np.testing.assert_allclose(mirrored, own[:, swap], atol=2e-6)
    assert not np.allclose(mirrored, own, atol=1e-3)  # the swap is not the identity here


def test_mirror_symmetric_coder_codes_once_with_the_vectors_of_coding_the_mirror_images():
    feats = _features()
    view = (
        Codebook(n_clusters=16, max_descriptors=2000, random_state=0, mirror=True)
        .fit(feats)
        .transform(feats)
    )
    assert mirror_permutation(feats, view.centers, (1, 2)) is not None
    plain = PyramidCoder(power=1.0)
    twice = plain.transform(view) + plain.transform(CodebookView(feats.mirrored(), view.centers))
    for power in (1.0, 0.5):
        once = MirrorPyramidCoder(power=power).transform(view)
        np.testing.assert_allclose(once, (twice / 2) ** power, rtol=1e-5, atol=1e-6)
    once = MirrorPyramidCoder(power=0.5).transform(view)
    again = MirrorPyramidCoder(power=0.5).transform(CodebookView(feats.mirrored(), view.centers))
    np.testing.assert_allclose(once, again, atol=2e-6)  # a window and its mirror: one vector


def test_a_codebook_that_is_not_mirror_closed_is_coded_twice():
    feats = _features()
    book = Codebook(n_clusters=16, max_descriptors=2000, random_state=0).fit(feats)
    assert mirror_permutation(feats, book.cluster_centers_, (1, 2)) is None
    xy = feats.xy.copy()
    xy[0, 0] = 31.4 / 64  # mirrored to 31.6 px: the same cell, not the swapped one
    off_grid = FeatureSet(feats.descriptors, xy, feats.scale, feats.offsets, feats.kind)
    closed = Codebook(n_clusters=16, max_descriptors=2000, mirror=True).fit(feats).cluster_centers_
    assert mirror_permutation(off_grid, closed, (1, 2)) is None


def test_mirror_closed_codebook_is_refused_with_an_odd_size():
    with pytest.raises(ParameterError, match="even"):
        Codebook(n_clusters=15, mirror=True).fit(_features(2))
    with pytest.raises(ParameterError, match="even"):
        StudentConfig(K=999, mirror_codebook=True)
    with pytest.raises(ParameterError, match="dense"):
        StudentConfig(batched=True, detector="sift")
    cfg = StudentConfig(mirror_codebook=True, batched=True)
    steps = cfg.pipeline().named_steps
    assert steps["codebook"].mirror and steps["descriptors"].batched
    assert "mirror-closed codebook" in cfg.label and "BLAS dense SIFT" in cfg.label
    assert cfg.encoding_key() != StudentConfig().encoding_key()
