"""The O(N^2) pairwise roughness kernel (eqs. 3.2-3.4), compiled with numba.

For every patch: Delta over the strict lower triangle only (each unordered pair once), the largest
omega values kept in a min-heap of size omega (partial selection, no full sort), then
``R = sum_i W_i * upsilon^i`` over W sorted ascending (eq. 3.3).

Pruning keeps results exact: with the coefficients non-negative (the signs of eq. 3.4 are written
out), each term of Delta can be replaced by a bound in the safe direction and the result bounds
Delta from above. The scoring kernel bounds every power ``x^e`` by ``x^floor(e)`` and ``x^ceil(e)``
(products and selects only, so the loop over a row vectorizes) and scores a pair exactly only when
its bound beats the heap's minimum; the fitting kernel walks pairs pre-sorted by falling |dz| and
stops the whole patch at the first whose ``a1 |dz|^a2 - 2 P_min`` cannot enter (``P = a7 |roll|^a8 +
a9 |pitch|^a10`` per point).

``max_dxy`` drops pairs farther apart in x-y (``inf`` for the self-supervised score; the Stanley
baseline uses a finite radius). A patch without pairs scores ``empty`` (0 for the baseline, NaN
otherwise; callers refuse such patches before scoring).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: Relative margin on the pruning bound so rounding can never skip a pair that would enter.
_MARGIN = 1e-12


@njit(cache=True, inline="always")
def _pow(x, e):
    """``x ** e`` for x >= 0, without the libm call when e is a multiple of 1/8 up to 8 -- the
    exponents the coordinate descent meets (it starts from 1 and moves in halving steps): whole
    powers by multiplication, the eighths by nested square roots. Monotone in x, as the pruning
    needs, and within a few ulp of ``x ** e``."""
    m8 = e * 8.0
    if m8 > 0.0 and m8 <= 64.0 and m8 == np.floor(m8):
        m = int(m8)
        r = 1.0
        for _ in range(m >> 3):
            r *= x
        if m & 7:
            s = np.sqrt(x)
            if m & 4:
                r *= s
            if m & 3:
                f = np.sqrt(s)
                if m & 2:
                    r *= f
                if m & 1:
                    r *= np.sqrt(f)
        return r
    return x**e


@njit(cache=True, inline="always")
def _push(heap, count, omega, value):
    """Keep the ``omega`` largest values seen in the min-heap ``heap[:count]``; return the new
    count."""
    if count < omega:
        i = count
        heap[i] = value
        while i > 0:
            parent = (i - 1) >> 1
            if heap[parent] <= heap[i]:
                break
            heap[parent], heap[i] = heap[i], heap[parent]
            i = parent
        return count + 1
    if value <= heap[0]:
        return count
    heap[0] = value
    i = 0
    while True:
        left = 2 * i + 1
        if left >= count:
            break
        child = left
        if left + 1 < count and heap[left + 1] < heap[left]:
            child = left + 1
        if heap[i] <= heap[child]:
            break
        heap[child], heap[i] = heap[i], heap[child]
        i = child
    return count


@njit(cache=True, inline="always")
def _weighted_sum(heap, count, upsilon, empty):
    """Eq. 3.3: the kept values sorted ascending (in place: the heap is spent), weighted by
    upsilon^i."""
    if count == 0:
        return empty
    w = heap[:count]
    for i in range(1, count):  # insertion sort: short, and the heap is half ordered already
        v = w[i]
        j = i
        while j > 0 and w[j - 1] > v:
            w[j] = w[j - 1]
            j -= 1
        w[j] = v
    total = 0.0
    weight = 1.0
    for i in range(count):
        total += w[i] * weight
        weight *= upsilon
    return total


@njit(cache=True, inline="always")
def _pow_eighths(x, whole, m4, m2, m1):
    """:func:`_pow` bit for bit for an exponent of ``whole + (4 m4 + 2 m2 + m1) / 8``, without
    branches on x (the same products in the same order; the ones skipped there are products by 1
    here), so a loop calling it vectorizes."""
    r = 1.0
    for k in range(8):
        r *= x if whole > k else 1.0
    s = np.sqrt(x)
    f = np.sqrt(s)
    r *= s if m4 else 1.0
    r *= f if m2 else 1.0
    r *= np.sqrt(f) if m1 else 1.0
    return r


@njit(cache=True, parallel=True)
def point_penalty(points, a):
    """Per point ``a7 |roll_rate|^a8 + a9 |pitch_rate|^a10`` (the last two terms of eq. 3.4)."""
    n = points.shape[0]
    out = np.empty(n)
    e8, e10 = a[7] * 8.0, a[9] * 8.0
    if 0.0 < e8 <= 64.0 and e8 == np.floor(e8) and 0.0 < e10 <= 64.0 and e10 == np.floor(e10):
        m8, m10 = int(e8), int(e10)
        w8, w10 = m8 >> 3, m10 >> 3
        for i in prange(n):
            out[i] = a[6] * _pow_eighths(abs(points[i, 4]), w8, m8 & 4, m8 & 2, m8 & 1) + a[
                8
            ] * _pow_eighths(abs(points[i, 5]), w10, m10 & 4, m10 & 2, m10 & 1)
    else:
        for i in prange(n):
            out[i] = a[6] * _pow(abs(points[i, 4]), a[7]) + a[8] * _pow(abs(points[i, 5]), a[9])
    return out


@njit(cache=True, inline="always")
def _int_pow(x, x2, x4, x8, m, one):
    """``x ** m`` for a whole ``0 <= m < 16`` from the given x, x^2, x^4, x^8 (``one`` of x's type):
    selects and products only, so a loop calling it still vectorizes."""
    return (
        (x if m & 1 else one)
        * (x2 if m & 2 else one)
        * (x4 if m & 4 else one)
        * (x8 if m & 8 else one)
    )


@njit(cache=True, inline="always")
def _pow_below(x, lo, hi, one):
    """A lower bound of ``x ** e`` (x >= 0) for ``lo <= e <= hi`` whole, ``hi - lo <= 1``: the
    smaller of the two powers, ``x^lo min(1, x)``."""
    x2 = x * x
    x4 = x2 * x2
    return _int_pow(x, x2, x4, x4 * x4, lo, one) * (min(one, x) if hi > lo else one)


@njit(cache=True, inline="always")
def _pow_above(x, lo, hi, one):
    """An upper bound of ``x ** e`` (x >= 0) for ``lo <= e <= hi`` whole, ``hi - lo <= 1``: the
    larger of the two powers, ``x^lo max(1, x)``."""
    x2 = x * x
    x4 = x2 * x2
    return _int_pow(x, x2, x4, x4 * x4, lo, one) * (max(one, x) if hi > lo else one)


@njit(cache=True, inline="always")
def _delta(points, penalty, r, c, a):
    """Eq. 3.4 for the pair (r, c), term by term in a fixed order (the same rounding everywhere; the
    same value for (c, r))."""
    dx = points[r, 0] - points[c, 0]
    dy = points[r, 1] - points[c, 1]
    gain = a[0] * _pow(abs(points[r, 2] - points[c, 2]), a[1])
    t_term = a[2] * _pow(abs(points[r, 3] - points[c, 3]), a[3])
    return ((gain - t_term) - a[4] * _pow(np.sqrt(dx * dx + dy * dy), a[5])) - (
        penalty[r] + penalty[c]
    )


#: Vector width the bands are padded to (float32 lanes of two AVX registers), so the bound loop has
#: no scalar remainder.
_LANES = 16
_F32_ONE = np.float32(1.0)
#: How far float32 rounding can move a bound, in units of the largest its terms can be in the patch:
#: each difference is off by at most 3 float32 roundings of the patch's extent, a power of degree <=
#: 8 multiplies that by <= 8 and adds <= 7 roundings, and the four terms' sum adds a few more; 256
#: is several times that.
_F32_SLACK = 256.0 * 2.0**-24
#: ... plus what underflow can lose, per unit of the coefficients (100 times float32's smallest
#: normal).
_F32_TINY = 1e-36


@njit(cache=True, inline="always")
def _scan_bands(points, penalty, a, bound, heap, count, omega, floor, start, i, n, half):
    """Score exactly each pair (i, i + d mod n) of point i whose bound beats the heap's minimum
    ``floor``; return the new heap count and floor."""
    for d in range(1, half + 1):
        if bound[d, i] > floor:
            c = i + d if i + d < n else i + d - n
            count = _push(heap, count, omega, _delta(points, penalty, start + i, start + c, a))
            if count == omega:
                floor = heap[0]
    return count, floor


@njit(cache=True, error_model="numpy")
def _score_patches(points, offsets, penalty, a, upsilon, omega, max_dxy, empty, max_n, k0, k1, out):
    """:func:`patch_scores` of the patches ``k0 .. k1 - 1`` into ``out``, with one set of scratch
    arrays. A function of its own, which the parallel loop only calls: with this body inside the
    loop, numba's parallel passes made the kernel's first compile take 1.8x the CPU time."""
    lo2, hi2 = int(np.floor(a[1])), int(np.ceil(a[1]))
    lo4, hi4 = int(np.floor(a[3])), int(np.ceil(a[3]))
    lo6, hi6 = int(np.floor(a[5])), int(np.ceil(a[5]))
    a1, a3, a5 = np.float32(a[0]), np.float32(a[2]), np.float32(a[4])
    one = _F32_ONE
    stride = (max_n + _LANES - 1) // _LANES * _LANES
    heap = np.empty(max(omega, 1))
    bound = np.empty((max_n // 2 + 1, stride), np.float32)  # bound[d, i]: the pair (i, i + d mod n)
    best = np.empty(stride, np.float32)  # best[i]: the largest bound[d, i] over d, at d = best_d[i]
    best_d = np.zeros(stride, np.int64)
    owners = np.empty(max_n, np.int64)
    ranked = np.empty(max_n, np.float32)  # best[owners[j]]
    unlisted = np.ones(max_n, np.bool_)
    soa = np.empty((5, stride + max_n), np.float32)  # columns relative to the first point, wrapped
    xs, ys, zs, ts, ps = soa[0], soa[1], soa[2], soa[3], soa[4]
    for k in range(k0, k1):
        start, n = offsets[k], offsets[k + 1] - offsets[k]
        if n < 2:
            out[k] = empty
            continue
        width = (n + _LANES - 1) // _LANES * _LANES
        half = n // 2
        x0, y0, z0, t0 = points[start, 0], points[start, 1], points[start, 2], points[start, 3]
        ex = ey = ez = et = p_max = 0.0
        for i in range(n):
            o = start + i
            dx, dy, dz, dt = (
                points[o, 0] - x0,
                points[o, 1] - y0,
                points[o, 2] - z0,
                points[o, 3] - t0,
            )
            ex, ey, ez, et = (
                max(ex, abs(dx)),
                max(ey, abs(dy)),
                max(ez, abs(dz)),
                max(et, abs(dt)),
            )
            p_max = max(p_max, penalty[o])
            xs[i], ys[i], zs[i], ts[i], ps[i] = dx, dy, dz, dt, penalty[o]
        for i in range(n, width + half):  # wrapped: column i + d is point (i + d) mod n
            xs[i], ys[i], zs[i], ts[i], ps[i] = (
                xs[i - n],
                ys[i - n],
                zs[i - n],
                ts[i - n],
                ps[i - n],
            )
        # the largest each term can be here (pair differences are at most twice the extents)
        size = (
            a[0] * _pow_above(2.0 * ez, lo2, hi2, 1.0)
            + a[2] * _pow_above(2.0 * et, lo4, hi4, 1.0)
            + a[4] * _pow_above(2.0 * np.sqrt(ex * ex + ey * ey), lo6, hi6, 1.0)
            + 2.0 * p_max
        )
        exact_only = not size < 1e30  # float32 could overflow: bound nothing, score every pair
        slack = (
            np.float32(_F32_SLACK * size + _F32_TINY * (1.0 + a[0] + a[2] + a[4]))
            if not exact_only
            else one
        )
        best[:width] = -np.inf
        for d in range(1, half + 1):
            row = bound[d]
            if exact_only:
                row[:width] = np.inf
            else:
                for i in range(width):
                    c = i + d
                    dx = xs[i] - xs[c]
                    dy = ys[i] - ys[c]
                    dxy = np.sqrt(dx * dx + dy * dy)
                    row[i] = (
                        (
                            (
                                a1 * _pow_above(abs(zs[i] - zs[c]), lo2, hi2, one)
                                - a3 * _pow_below(abs(ts[i] - ts[c]), lo4, hi4, one)
                            )
                            - a5 * _pow_below(dxy, lo6, hi6, one)
                        )
                        - (ps[i] + ps[c])
                    ) + slack
            if max_dxy < np.inf:  # the radius exactly as the exact version tests it
                for i in range(n):
                    c = i + d if i + d < n else i + d - n
                    dx = points[start + i, 0] - points[start + c, 0]
                    dy = points[start + i, 1] - points[start + c, 1]
                    if np.sqrt(dx * dx + dy * dy) > max_dxy:
                        row[i] = -np.inf
            if 2 * d == n:
                row[d:width] = -np.inf
            for i in range(width):
                if row[i] > best[i]:
                    best[i] = row[i]
                    best_d[i] = d
        # the omega points of largest best bound, in falling order (insertion into a short
        # list); the others come after them, in any order
        listed = min(omega, n)
        kept = 0
        for i in range(n):
            v = best[i]
            if kept == listed:
                if not v > ranked[listed - 1]:
                    continue
                kept -= 1
            j = kept
            while j > 0 and ranked[j - 1] < v:
                ranked[j] = ranked[j - 1]
                owners[j] = owners[j - 1]
                j -= 1
            ranked[j] = v
            owners[j] = i
            kept += 1
        count = 0
        floor = -np.inf  # what a pair must beat to enter: the heap's minimum once it is full
        for j in range(listed):
            i = owners[j]
            if not ranked[j] > floor:
                break
            d = best_d[i]
            bound[d, i] = -np.inf  # scored: not again
            c = i + d if i + d < n else i + d - n
            count = _push(heap, count, omega, _delta(points, penalty, start + i, start + c, a))
            if count == omega:
                floor = heap[0]
        rest = listed < n
        for j in range(listed):
            if not ranked[j] > floor:
                rest = False  # nor can any point not listed (their best is at most ranked[-1])
                break
            count, floor = _scan_bands(
                points, penalty, a, bound, heap, count, omega, floor, start, owners[j], n, half
            )
        if rest:
            for j in range(listed):
                unlisted[owners[j]] = False
            for i in range(n):
                if unlisted[i] and best[i] > floor:
                    count, floor = _scan_bands(
                        points, penalty, a, bound, heap, count, omega, floor, start, i, n, half
                    )
            for j in range(listed):
                unlisted[owners[j]] = True
        out[k] = _weighted_sum(heap, count, upsilon, empty)


@njit(cache=True, parallel=True)
def patch_scores(points, offsets, a, upsilon, omega, max_dxy, empty):
    """R (eq. 3.3) for every patch ``points[offsets[k]:offsets[k+1]]`` straight from the points.

    Every unordered pair once, as the pairs (i, i + d mod n) for d = 1 .. n // 2 (for even n the
    last band takes i < n / 2 only): n // 2 bands of equal width, padded to the vector width, so the
    bound loop is one long vector loop rather than short rows. Per patch: (1) an upper bound U >=
    Delta of every pair in float32 (each power bounded by the whole powers around it; the
    coordinates taken relative to the patch's first point; a slack covers the rounding, see
    ``_F32_SLACK``); (2) the heap seeded with the exact Delta of the best pair of each of the omega
    points whose best U is largest (a short insertion-sorted list), so its minimum starts high; (3)
    the exact Delta (:func:`_delta`) of every other pair whose U beats the heap's minimum: first
    those omega points in falling order of their best U, stopping at the first whose best U cannot
    enter (nor then can any other point's), else all other points after them. Every kept value is an
    exact Delta, so the scores do not depend on the pruning (bit for bit). Patches are handed out in
    chunks, each with its scratch arrays allocated once."""
    n_patches = len(offsets) - 1
    penalty = point_penalty(points, a)
    out = np.empty(n_patches)
    max_n = 2
    for k in range(n_patches):
        max_n = max(max_n, offsets[k + 1] - offsets[k])
    n_chunks = min(n_patches, 256)  # enough for the threads to balance
    for chunk in prange(n_chunks):
        k0, k1 = chunk * n_patches // n_chunks, (chunk + 1) * n_patches // n_chunks
        _score_patches(
            points, offsets, penalty, a, upsilon, omega, max_dxy, empty, max_n, k0, k1, out
        )
    return out


@njit(cache=True, parallel=True)
def _count_pairs(points, offsets, max_dxy):
    n_patches = len(offsets) - 1
    counts = np.zeros(n_patches, np.int64)
    for k in prange(n_patches):
        start, stop = offsets[k], offsets[k + 1]
        if max_dxy == np.inf:
            n = stop - start
            counts[k] = n * (n - 1) // 2
            continue
        m = 0
        for r in range(start + 1, stop):
            for c in range(start, r):
                dx = points[r, 0] - points[c, 0]
                dy = points[r, 1] - points[c, 1]
                if np.sqrt(dx * dx + dy * dy) <= max_dxy:
                    m += 1
        counts[k] = m
    return counts


@njit(cache=True, parallel=True)
def _fill_pairs(points, offsets, max_dxy, pair_offsets, dz, dt, dxy, rows, cols):
    n_patches = len(offsets) - 1
    for k in prange(n_patches):
        start, stop = offsets[k], offsets[k + 1]
        p0, p1 = pair_offsets[k], pair_offsets[k + 1]
        m = p1 - p0
        if m == 0:
            continue
        pdz = np.empty(m)
        pdt = np.empty(m)
        pdxy = np.empty(m)
        pr = np.empty(m, np.int64)
        pc = np.empty(m, np.int64)
        i = 0
        for r in range(start + 1, stop):
            for c in range(start, r):
                dx = points[r, 0] - points[c, 0]
                dy = points[r, 1] - points[c, 1]
                d = np.sqrt(dx * dx + dy * dy)
                if d > max_dxy:
                    continue
                pdz[i] = abs(points[r, 2] - points[c, 2])
                pdt[i] = abs(points[r, 3] - points[c, 3])
                pdxy[i] = d
                pr[i] = r
                pc[i] = c
                i += 1
        order = np.argsort(-pdz, kind="mergesort")
        for j in range(m):
            o = order[j]
            dz[p0 + j] = pdz[o]
            dt[p0 + j] = pdt[o]
            dxy[p0 + j] = pdxy[o]
            rows[p0 + j] = pr[o]
            cols[p0 + j] = pc[o]


def build_pairs(points, offsets, max_dxy=np.inf):
    """Per-patch pair arrays for fitting, computed once: |dz| (sorted falling within each patch),
    |dtau|, |dxy| and the two point indices; returns ``(pair_offsets, dz, dt, dxy, rows, cols)``.

    The differences are stored as float32 (20 bytes a pair): the search only ranks candidates; the
    fitted model's threshold is then set from the exact float64 scores of :func:`patch_scores`."""
    counts = _count_pairs(points, offsets, float(max_dxy))
    pair_offsets = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(counts, out=pair_offsets[1:])
    m = int(pair_offsets[-1])
    dz, dt, dxy = np.empty(m, np.float32), np.empty(m, np.float32), np.empty(m, np.float32)
    rows, cols = np.empty(m, np.int32), np.empty(m, np.int32)
    _fill_pairs(points, offsets, float(max_dxy), pair_offsets, dz, dt, dxy, rows, cols)
    return pair_offsets, dz, dt, dxy, rows, cols


@njit(cache=True, parallel=True)
def powered(x, exponent):
    """``x ** exponent`` element-wise into float32: one term of eq. 3.4 with a unit coefficient."""
    out = np.empty(len(x), np.float32)
    e = exponent * 8.0
    if 0.0 < e <= 64.0 and e == np.floor(e):
        m = int(e)
        for i in prange(len(x)):
            out[i] = _pow_eighths(np.float64(x[i]), m >> 3, m & 4, m & 2, m & 1)
    else:
        for i in prange(len(x)):
            out[i] = _pow(np.float64(x[i]), exponent)
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def pair_scores(
    pair_offsets, u_dz, u_dt, u_dxy, rows, cols, offsets, penalty, a1, a3, a5, upsilon, omega, empty
):
    """R (eq. 3.3) for every patch from pre-computed pairs (:func:`build_pairs`) whose three pair
    terms are already raised to their exponents (:func:`powered`): ``Delta = a1 u_dz - a3 u_dt - a5
    u_dxy - (P_r + P_c)``. Changing a coefficient then costs no power at all, an exponent one pass
    of :func:`powered` over one term; pairs come sorted by falling |dz|, so a patch stops at the
    first pair whose ``a1 u_dz - 2 P_min`` cannot enter the heap."""
    n_patches = len(pair_offsets) - 1
    out = np.empty(n_patches)
    for k in prange(n_patches):
        heap = np.empty(max(omega, 1))
        count = 0
        start, stop = offsets[k], offsets[k + 1]
        p_min2 = 2.0 * penalty[start:stop].min() if stop > start else 0.0
        for j in range(pair_offsets[k], pair_offsets[k + 1]):
            gain = a1 * np.float64(u_dz[j])
            if count == omega:
                if gain - p_min2 <= heap[0] - _MARGIN * abs(heap[0]):
                    break  # |dz| only falls from here: no later pair can enter the heap
                pen = penalty[rows[j]] + penalty[cols[j]]
                if gain - pen <= heap[0]:
                    continue
                partial = gain - a3 * np.float64(u_dt[j])
                if partial - pen <= heap[0]:
                    continue
            else:
                pen = penalty[rows[j]] + penalty[cols[j]]
                partial = gain - a3 * np.float64(u_dt[j])
            delta = partial - a5 * np.float64(u_dxy[j]) - pen
            count = _push(heap, count, omega, delta)
        out[k] = _weighted_sum(heap, count, upsilon, empty)
    return out


class PairTerms:
    """The fit's pair cache: pairs built once; each term raised to an exponent, and the point
    penalties (a7..a10), computed at most once per value tried (the current best's and the latest
    trial's are kept: 9 of the 13 parameters a trial changes leave the penalties alone)."""

    def __init__(self, points, offsets, max_dxy=np.inf, pairs=None):
        self.points = points
        self.offsets = offsets
        self.pairs = build_pairs(points, offsets, max_dxy) if pairs is None else pairs
        self._kept: dict[tuple, np.ndarray] = {}

    @property
    def n_pairs(self) -> int:
        return int(self.pairs[0][-1])

    def _latest_two(self, key: tuple, make) -> np.ndarray:
        """``make()`` for ``key = (kind, *values)``, keeping the latest two values of each kind."""
        if key not in self._kept:
            stale = [k for k in self._kept if k[0] == key[0]]
            if len(stale) >= 2:
                del self._kept[stale[0]]
            self._kept[key] = make()
        return self._kept[key]

    def term(self, which: int, exponent: float) -> np.ndarray:
        e = float(exponent)
        return self._latest_two((which, e), lambda: powered(self.pairs[1 + which], e))

    def penalty(self, a: np.ndarray) -> np.ndarray:
        """:func:`point_penalty` of the points for ``a``."""
        rates = tuple(float(v) for v in a[6:10])
        return self._latest_two(("penalty", *rates), lambda: point_penalty(self.points, a))

    def scores(self, penalty, a, upsilon, omega, empty):
        pair_offsets, _, _, _, rows, cols = self.pairs
        return pair_scores(
            pair_offsets,
            self.term(0, a[1]),
            self.term(1, a[3]),
            self.term(2, a[5]),
            rows,
            cols,
            self.offsets,
            penalty,
            float(a[0]),
            float(a[2]),
            float(a[4]),
            upsilon,
            omega,
            empty,
        )


def patch_scores_numpy(points, offsets, a, upsilon, omega, max_dxy=np.inf, empty=np.nan):
    """The plain numpy version of :func:`patch_scores` (full N x N matrices, full sort): the
    reference the numba kernel is tested and benchmarked against."""
    a = np.asarray(a, dtype=np.float64)
    out = np.empty(len(offsets) - 1)
    for k in range(len(offsets) - 1):
        p = points[offsets[k] : offsets[k + 1]]
        dz = np.abs(p[:, None, 2] - p[None, :, 2])
        dt = np.abs(p[:, None, 3] - p[None, :, 3])
        dxy = np.sqrt((p[:, None, 0] - p[None, :, 0]) ** 2 + (p[:, None, 1] - p[None, :, 1]) ** 2)
        pen = a[6] * np.abs(p[:, 4]) ** a[7] + a[8] * np.abs(p[:, 5]) ** a[9]
        s = (
            a[0] * dz ** a[1]
            - a[2] * dt ** a[3]
            - a[4] * dxy ** a[5]
            - (pen[:, None] + pen[None, :])
        )
        r, c = np.tril_indices(len(p), k=-1)
        w = s[r, c][dxy[r, c] <= max_dxy]
        if len(w) == 0:
            out[k] = empty
            continue
        w = np.sort(w)[-omega:]
        out[k] = float(np.sum(w * upsilon ** np.arange(len(w))))
    return out
