"""Search over feature parameters (thesis 4.5): the space has many local minima, so it is searched.

``coordinate``: one grid per parameter, the others held at the current best (the conditional-
independence assumption), repeated for ``passes``; a key that is a tuple of names is searched
jointly over the product of its grids (HOG's window / block / stride / cell must divide each other,
so one-at-a-time steps from the defaults would reach few valid settings); ``random``: settings drawn
from the product of the grids; ``exhaustive``: the whole product (only where it is small). The
settings of one step are scored in parallel; the score is a pure function of (setting, data) so a
Dask layer can dispatch it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from joblib import Parallel, delayed

from learn2drive.errors import Learn2DriveError, ParameterError
from learn2drive.features.objective import feature_params, score_setting
from learn2drive.progress import Progress, silent

HOG_GEOMETRY = ("win_size", "block_size", "block_stride", "cell_size")
_HOG_GEOMETRY_GRIDS = (
    [8, 12, 16, 20, 24, 32],
    [4, 6, 8, 12, 16, 20, 24, 32],
    [2, 4, 6, 8, 10, 12, 16],
    [2, 4, 6, 8, 12, 16],
)
HOG_MAX_LENGTH = 2048  # geometry settings with longer descriptors are left out (cost, not quality)


def _hog_geometries() -> list[tuple]:
    out = []
    for w, b, s, c in itertools.product(*_HOG_GEOMETRY_GRIDS):
        if (
            b <= w
            and b % c == 0
            and (w - b) % s == 0
            and ((w - b) // s + 1) ** 2 * (b // c) ** 2 * 9 <= HOG_MAX_LENGTH
        ):
            out.append((w, b, s, c))
    return out


#: Per-parameter grids (the well-known good ranges; thesis table 4.1 values included).
SPACES: dict[str, dict] = {
    "hog": {
        HOG_GEOMETRY: _hog_geometries(),
        "aperture": [1, 3],
        "sigma": [None, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0],
        "l2_threshold": [0.05, 0.1, 0.2, 0.3, 0.4, 0.51, 0.61, 0.8, 1.0],
        "gamma_correction": [False, True],
    },
    "sift": {
        "magnification": [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0],
        "window_sigma": [0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 100.0],
        "ori_bins": [3, 4, 6, 8, 12, 18, 36, 72],
        "ori_sigma": [0.5, 1.0, 1.5, 2.0, 3.0],
        "ori_radius": [1.0, 2.0, 3.0, 4.0],
        "ori_smooth_passes": [0, 1, 2, 4],
        "ori_peak_ratio": [0.5, 0.65, 0.8, 0.9, 1.0],
        "rotation_invariant": [True, False],
        "clip": [0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0],
        "sigma": [0.8, 1.0, 1.3, 1.6, 2.0, 2.5, 3.0],
        "init_sigma": [0.0, 0.5, 1.0],
    },
}

METHODS = ("coordinate", "random", "exhaustive")

#: The thesis's learned HOGs (table 4.1: 32/32/10/16 and 12/12/4/6) are both 36 long: it searched
#: every parameter "except parameters varying descriptor length" (sec. 4.6.2).
THESIS_HOG_LENGTH = 36


def hog_space(length: int | None = THESIS_HOG_LENGTH) -> dict:
    """:data:`SPACES` ``["hog"]`` with only the geometries whose descriptor is ``length`` long
    (None: all). Eq. 4.2 is a per-element mean, so over lengths it compares unlike quantities
    (docs/features_claim.md measures it favouring tiny windows)."""
    space = dict(SPACES["hog"])
    if length is not None:
        geometries = [
            g
            for g in space[HOG_GEOMETRY]
            if ((g[0] - g[1]) // g[2] + 1) ** 2 * (g[1] // g[3]) ** 2 * 9 == length
        ]
        if not geometries:
            raise ParameterError(f"no HOG geometry in the search grid is {length} long")
        space[HOG_GEOMETRY] = geometries
    return space


def per_parameter(space: dict) -> dict:
    """The same space with joint (tuple) keys split into one grid per parameter (cheaper,
    approximate)."""
    out = {}
    for key, values in space.items():
        if isinstance(key, tuple):
            for i, name in enumerate(key):
                out[name] = sorted({v[i] for v in values})
        else:
            out[key] = values
    return out


@dataclass
class SearchResult:
    """Best setting found, its score, and every (setting, score) evaluated, in order."""

    feature: str
    best: dict
    best_score: float
    start_score: float
    history: list[tuple[dict, float]] = field(default_factory=list)
    invalid: int = 0  # settings skipped because the parameters are inconsistent (e.g. HOG sizes)
    method: str = "coordinate"

    def worst(self) -> tuple[dict, float]:
        """The worst evaluated setting (for scores where lower is better)."""
        return max(self.history, key=lambda h: h[1])

    def to_dict(self) -> dict:
        return {
            "feature": self.feature,
            "method": self.method,
            "best": self.best,
            "best_score": self.best_score,
            "start_score": self.start_score,
            "evaluated": len(self.history),
            "invalid": self.invalid,
            "history": [{"params": p, "score": s} for p, s in self.history],
        }


def _valid(feature: str, setting: dict) -> bool:
    try:
        feature_params(feature, setting)
    except ParameterError:
        return False
    return True


def _score_all(settings, score, feature, data, n_jobs):
    if n_jobs == 1 or len(settings) == 1:
        return [score(feature, s, data) for s in settings]
    return Parallel(n_jobs=n_jobs)(delayed(score)(feature, s, data) for s in settings)


def search(
    feature: str,
    data,
    *,
    space: dict | None = None,
    start: dict | None = None,
    method: str = "coordinate",
    passes: int = 2,
    n_random: int = 100,
    max_exhaustive: int = 5000,
    score=score_setting,
    n_jobs: int = 2,
    seed: int = 0,
    progress: Progress | None = None,
) -> SearchResult:
    """Minimise ``score(feature, setting, data)`` over ``space`` (default: :data:`SPACES`).

    ``progress(scored, total)`` follows the settings scored (``total`` 0 in a coordinate search,
    whose length depends on where it goes)."""
    if method not in METHODS:
        raise ParameterError(f"unknown search method {method!r}; known: {', '.join(METHODS)}")
    if passes < 1 or n_random < 1:
        raise ParameterError(f"passes and n_random must be >= 1 (got {passes}, {n_random})")
    space = SPACES[feature] if space is None else space
    feature_params(feature)  # unknown feature -> ParameterError before work
    current = feature_params(feature, start).as_dict()
    names_in_space = {n for key in space for n in (key if isinstance(key, tuple) else (key,))}
    unknown = names_in_space - set(current)
    if unknown:
        raise ParameterError(f"{feature} has no parameters {sorted(unknown)}")
    start_score = score(feature, current, data)
    history = [(dict(current), start_score)]
    best, best_score, invalid = dict(current), start_score, 0
    report, tried = progress or silent, 0

    def run(settings, planned=0):
        nonlocal best, best_score, invalid, tried
        ok = [s for s in settings if _valid(feature, s)]
        invalid += len(settings) - len(ok)
        scores = _score_all(ok, score, feature, data, n_jobs)
        history.extend(zip(ok, scores))
        tried += len(settings)
        report(tried, planned)
        for s, v in zip(ok, scores):
            if v < best_score:
                best, best_score = dict(s), v

    if method == "coordinate":
        for _ in range(passes):
            for key, values in space.items():
                names = key if isinstance(key, tuple) else (key,)
                steps = [dict(zip(names, v if isinstance(key, tuple) else (v,))) for v in values]
                run([{**best, **st} for st in steps if any(best[n] != st[n] for n in names)])
    else:
        keys = list(space)
        total = int(np.prod([len(space[k]) for k in keys]))
        if method == "exhaustive":
            if total > max_exhaustive:
                raise ParameterError(
                    f"exhaustive search over {total} settings "
                    f"exceeds max_exhaustive={max_exhaustive}"
                )
            combos = list(itertools.product(*(space[k] for k in keys)))
        else:
            rng = np.random.default_rng(seed)
            combos = [
                tuple(space[k][rng.integers(len(space[k]))] for k in keys) for _ in range(n_random)
            ]
        settings = []
        for combo in combos:
            st = dict(current)
            for key, v in zip(keys, combo):
                st.update(zip(key, v) if isinstance(key, tuple) else {key: v})
            settings.append(st)
        run(settings, len(settings))
    report(tried, tried)
    if not np.isfinite(best_score):
        raise Learn2DriveError(f"search for {feature}: no setting gave a finite score")
    return SearchResult(
        feature, best, float(best_score), float(start_score), history, invalid, method
    )
