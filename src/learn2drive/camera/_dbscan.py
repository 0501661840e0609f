"""DBSCAN over a laser scan's points, with scikit-learn's labels, in one compiled pass.

scikit-learn's ``DBSCAN`` keeps every point's neighbour list as a Python object and walks them
point by point: ~0.6 s for a KITTI scan's 15,000 points in view (7.9 M neighbour pairs), ~85 % of
the laser teacher's time per frame. Here the points are binned into cubes whose diagonal is just
under ``eps`` (the grid DBSCAN of Gunawan, 2013): the points of one cube are all neighbours, so a
cube holding ``min_points`` points holds only core points, the core points of one cube belong to one
cluster, and two cubes' clusters join as soon as one pair of their core points is within ``eps``.
The result is scikit-learn's labelling exactly, numbering included: its depth-first walk starts a
cluster at each not yet labelled core point in index order (so clusters are numbered by their
lowest-index core point), and a border point takes the first cluster that reaches it (the lowest
number among its core neighbours). Distances are compared as scikit-learn's k-d tree compares them
(the squared distance, summed x, y, z, against ``eps ** 2``), tie for tie
(tests/camera/test_dbscan.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Cubes of side eps / sqrt(3), shrunk so that rounding can never put two points of one cube more
#: than eps apart.
_SIDE = (1.0 - 1e-9) / np.sqrt(3.0)
#: Points up to eps apart lie at most this many cubes apart on each axis.
_REACH = 2


@njit(cache=True)
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True)
def _near(xyz, i, j, eps2):
    ex = xyz[i, 0] - xyz[j, 0]
    ey = xyz[i, 1] - xyz[j, 1]
    ez = xyz[i, 2] - xyz[j, 2]
    return ex * ex + ey * ey + ez * ez <= eps2


@njit(cache=True)
def _reaches(xyz, i, b, order, starts, core, eps2):
    """Whether a core point of cube ``b`` lies within eps of point ``i``."""
    for q in range(starts[b], starts[b + 1]):
        j = order[q]
        if core[j] and _near(xyz, i, j, eps2):
            return True
    return False


def _grid(xyz: np.ndarray, side: float):
    """Points sorted by cube (``order``), each cube's slice of them (``starts``), the cube of each
    point (``cube_of``), and each cube's neighbour cubes (``around``, -1 after the last)."""
    cells = np.floor(xyz / side).astype(np.int64)
    lo = cells.min(axis=0) - _REACH
    size = cells.max(axis=0) - lo + 1 + _REACH
    key = ((cells[:, 0] - lo[0]) * size[1] + (cells[:, 1] - lo[1])) * size[2] + (
        cells[:, 2] - lo[2]
    )
    order = np.argsort(key, kind="stable")
    keys, starts, inverse = np.unique(key[order], return_index=True, return_inverse=True)
    cube_of = np.empty(len(xyz), np.int64)
    cube_of[order] = inverse
    steps = np.arange(-_REACH, _REACH + 1)
    dx, dy, dz = np.meshgrid(steps, steps, steps, indexing="ij")
    offsets = ((dx * size[1] + dy) * size[2] + dz).ravel()
    return order, np.r_[starts, len(xyz)], cube_of, _around(keys, offsets)


@njit(cache=True)
def _around(keys, offsets):
    around = np.full((len(keys), len(offsets)), -1, np.int64)
    for c in range(len(keys)):
        m = 0
        for o in offsets:
            at = np.searchsorted(keys, keys[c] + o)
            if at < len(keys) and keys[at] == keys[c] + o:
                around[c, m] = at
                m += 1
    return around


@njit(cache=True)
def _labels(xyz, eps, min_points, order, starts, cube_of, around):
    n = xyz.shape[0]
    eps2 = eps * eps
    n_cubes = len(starts) - 1
    # Core points: a full cube's points are all core; elsewhere count up to min_points.
    core = np.zeros(n, np.bool_)
    for c in range(n_cubes):
        if starts[c + 1] - starts[c] >= min_points:
            for k in range(starts[c], starts[c + 1]):
                core[order[k]] = True
            continue
        for k in range(starts[c], starts[c + 1]):
            i = order[k]
            count = 0
            for b in around[c]:
                if b < 0 or count >= min_points:
                    break
                for q in range(starts[b], starts[b + 1]):
                    if _near(xyz, i, order[q], eps2):
                        count += 1
                        if count >= min_points:
                            break
            core[i] = count >= min_points
    # Clusters: union-find over the cubes that hold core points.
    has_core = np.zeros(n_cubes, np.bool_)
    for i in range(n):
        if core[i]:
            has_core[cube_of[i]] = True
    parent = np.arange(n_cubes)
    for c in range(n_cubes):
        if not has_core[c]:
            continue
        for b in around[c]:
            if b < 0:
                break
            if b <= c or not has_core[b] or _find(parent, b) == _find(parent, c):
                continue
            for k in range(starts[c], starts[c + 1]):
                i = order[k]
                if core[i] and _reaches(xyz, i, b, order, starts, core, eps2):
                    parent[_find(parent, b)] = _find(parent, c)
                    break
    # Number the clusters by their lowest-index core point, as scikit-learn's walk does.
    number = np.full(n_cubes, -1, np.int64)
    labels = np.full(n, -1, np.int64)
    next_label = 0
    for i in range(n):
        if core[i]:
            root = _find(parent, cube_of[i])
            if number[root] < 0:
                number[root] = next_label
                next_label += 1
            labels[i] = number[root]
    # Border points: the lowest cluster number among their core neighbours.
    for i in range(n):
        if core[i]:
            continue
        best = -1
        for b in around[cube_of[i]]:
            if b < 0:
                break
            if not has_core[b]:
                continue
            label = number[_find(parent, b)]
            if (best < 0 or label < best) and _reaches(xyz, i, b, order, starts, core, eps2):
                best = label
        labels[i] = best
    return labels


def dbscan_labels(xyz: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """Labels of ``sklearn.cluster.DBSCAN(eps=eps, min_samples=min_points).fit_predict(xyz)``
    for (n, 3) points: one per point, -1 for noise."""
    xyz = np.ascontiguousarray(xyz, np.float64)
    if len(xyz) == 0:
        return np.zeros(0, np.int64)
    return _labels(xyz, float(eps), int(min_points), *_grid(xyz, eps * _SIDE))
