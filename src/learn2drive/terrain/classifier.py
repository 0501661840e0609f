"""The laser roughness classifier of thesis 3.5 and its learning procedure of 3.7.

:class:`RoughnessClassifier` scores each event from its two rear-wheel patches: the pairwise
polynomial Delta (eq. 3.4, a1..a10), the top-omega sum weighted by upsilon^i (eq. 3.3), both wheels
combined as ``R_left^zeta + R_right^zeta`` (eq. 3.5), rugged when above mu. ``fit`` is the thesis's
coordinate descent maximising ``TP_rate - lambda * FP_rate``. :class:`ZDifferenceClassifier` (in
:mod:`learn2drive.terrain.baseline`) shares the machinery with a fixed pair score.

Two choices the thesis leaves open, made here and kept in one place:

* the coefficients a1, a3, a5, a7, a9 stay >= 0 and the exponents, upsilon and zeta > 0 (eq. 3.4
  writes the signs out; this also makes the kernel's pruning exact); omega is searched as a real
  number and used rounded, at least 1;
* R can be negative (every Delta term but the first is a penalty), so ``R^zeta`` is the sign-keeping
  power ``sign(R) |R|^zeta``; mu is set half-way between the two R_combined values the best cut
  separates, which classifies exactly like trying every R_combined as mu.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.metrics import make_scorer, roc_auc_score

from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.terrain import _kernel
from learn2drive.terrain.dataset import THESIS_POSITIVE_THRESHOLD, TerrainDataset

#: Names of the 13 learned parameters (mu, the 14th, is set by the threshold search).
PARAM_NAMES = (
    "a1",
    "a2",
    "a3",
    "a4",
    "a5",
    "a6",
    "a7",
    "a8",
    "a9",
    "a10",
    "upsilon",
    "omega",
    "zeta",
)
_COEFFS = (0, 2, 4, 6, 8)
_EXPONENTS = (1, 3, 5, 7, 9)
_UPSILON, _OMEGA, _ZETA = 10, 11, 12
_MAX_EXPONENT = 8.0
_MAX_OMEGA = 500

#: The starting guess B of the coordinate descent and its increments I (SI inputs: m, s, rad/s).
#: |dz| is worth 10 per metre, elapsed time and x-y distance cost 1 per s / m, roll and pitch
#: rates 0.1 per rad/s; linear exponents; ten pairs with mildly rising weights.
DEFAULT_A = (10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.1, 1.0, 0.1, 1.0)
DEFAULT_INCREMENTS = (5.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.05, 0.5, 0.05, 0.5, 0.2, 8.0, 0.5)

#: The thesis's learning settings (3.7, 3.8): lambda = 5, positives >= 0.02 G/mph.
THESIS_FIT = {"lam": 5.0, "positive_threshold": THESIS_POSITIVE_THRESHOLD}


def signed_power(x, zeta: float):
    """``sign(x) |x|^zeta``: eq. 3.5's power for an R that may be negative."""
    x = np.asarray(x, dtype=np.float64)
    return np.sign(x) * np.abs(x) ** zeta


def best_threshold(scores, positive, lam: float, *, best_cut: bool = False) -> tuple[float, ...]:
    """The cut of ``scores`` (rugged when score > mu) maximising ``TP_rate - lam * FP_rate``.

    Returns ``(objective, mu, tp_rate, fp_rate)``. Every distinct score is tried as a cut, plus
    "none rugged"; mu lies half-way between the lowest score called rugged and the next lower one.
    With ``best_cut`` a fifth value follows: the area under the ROC curve, which the fit uses to
    break ties -- above all on the plateau at 0 where no cut is worth calling anything rugged and
    the objective alone shows no way out.
    """
    scores = np.asarray(scores, dtype=np.float64)
    positive = np.asarray(positive, dtype=bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        raise DataFormatError(
            "terrain labels",
            f"need both positive and negative events, got {n_pos} positive "
            f"and {n_neg} negative (positive threshold too high or too low?)",
        )
    if not np.isfinite(scores).all():
        return (-np.inf, np.inf, 0.0, 0.0) + ((-np.inf,) if best_cut else ())
    order = np.argsort(-scores, kind="mergesort")
    s, p = scores[order], positive[order]
    tp = np.cumsum(p) / n_pos
    fp = np.cumsum(~p) / n_neg
    last_of_tie = np.r_[s[1:] != s[:-1], True]
    objective = np.where(last_of_tie, tp - lam * fp, -np.inf)
    k = int(np.argmax(objective))
    extra = ()
    if best_cut:  # Mann-Whitney: the chance a positive outscores a negative, ties half
        ranks = rankdata(scores)
        extra = (float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg)),)
    if objective[k] <= 0.0:  # calling nothing rugged scores 0
        return (0.0, float(s[0]) + 1.0, 0.0, 0.0) + extra
    mu = 0.5 * (s[k] + s[k + 1]) if k + 1 < len(s) else s[k] - 1.0
    return (float(objective[k]), float(mu), float(tp[k]), float(fp[k])) + extra


def thesis_objective(y_true, y_pred, *, lam: float = THESIS_FIT["lam"]) -> float:
    """The thesis's objective (eq. 3.6): ``TP_rate - lam * FP_rate`` of the rugged calls ``y_pred``
    against the truth ``y_true`` (both bool); lam = 5 in the thesis (a false alarm costs five
    hits)."""
    truth, pred = np.asarray(y_true, dtype=bool), np.asarray(y_pred, dtype=bool)
    if truth.shape != pred.shape or truth.all() or not truth.any():
        raise ParameterError(
            f"the objective needs positive and negative events and one call per event, got "
            f"{int(truth.sum())} positive of {truth.size}, {pred.size} calls"
        )
    return float(pred[truth].mean() - lam * pred[~truth].mean())


def thesis_scorer(lam: float = THESIS_FIT["lam"]):
    """A scorer (``scoring=`` of ``cross_val_score`` / ``GridSearchCV``) of :func:`thesis_objective`
    at mu: ``scorer(estimator, X, y)`` with ``y`` the events' labels (``X.labels(threshold)``)."""
    return make_scorer(thesis_objective, lam=lam)


def check_patches(dataset: TerrainDataset, *, min_points: int) -> None:
    """Refuse NaN / inf points and patches with fewer than ``min_points`` points, naming the
    event."""
    if not isinstance(dataset, TerrainDataset):
        raise ParameterError(
            f"expected a TerrainDataset (learn2drive.terrain.label_drive or "
            f"TerrainDataset.from_patches), got {type(dataset).__name__}"
        )
    src = dataset.meta.get("source", "terrain dataset")
    if not np.isfinite(
        dataset.points
    ).all():  # one pass over the array; the per-row test only to name the event
        bad = ~np.isfinite(dataset.points).all(axis=1)
        i = int(np.flatnonzero(bad)[0])
        k = int(np.searchsorted(dataset.offsets, i, side="right") - 1)
        raise DataFormatError(
            src,
            f"{int(bad.sum())} point(s) with NaN / inf coordinates",
            where=f"point {i}, event {k // 2} {'left right'.split()[k % 2]} patch",
        )
    small = np.flatnonzero(dataset.patch_sizes < min_points)
    if len(small):
        k = int(small[0])
        raise DataFormatError(
            src,
            f"{len(small)} patch(es) with fewer than {min_points} points (no pair to "
            f"compare); label_drive skips such events",
            where=f"event {k // 2} {'left right'.split()[k % 2]} patch, "
            f"{int(dataset.patch_sizes[k])} point(s)",
        )


class _PairwiseRoughness(ClassifierMixin, BaseEstimator):
    """Shared scoring and coordinate-descent fit; subclasses fix what Delta is and what is free."""

    _max_dxy = np.inf
    _empty = np.nan
    _min_points = 2
    _free: tuple[int, ...] = tuple(range(13))

    # -- parameters -------------------------------------------------------------------------
    def _initial_theta(self) -> np.ndarray:
        raise NotImplementedError

    def _theta(self) -> np.ndarray:
        return self.theta_ if hasattr(self, "theta_") else self._initial_theta()

    def _mu(self) -> float:
        return self.mu_ if hasattr(self, "mu_") else float(self.mu)

    @staticmethod
    def _valid(theta) -> bool:
        coeffs, exps = theta[list(_COEFFS)], theta[list(_EXPONENTS)]
        return bool(
            np.all(coeffs >= 0)
            and np.all((exps > 0) & (exps <= _MAX_EXPONENT))
            and 0 < theta[_UPSILON] <= 10
            and 1 <= round(theta[_OMEGA]) <= _MAX_OMEGA
            and 0 < theta[_ZETA] <= _MAX_EXPONENT
        )

    def _check_theta(self, theta) -> None:
        if not np.all(np.isfinite(theta)) or not self._valid(theta):
            named = ", ".join(f"{n}={v:g}" for n, v in zip(PARAM_NAMES, theta))
            raise ParameterError(
                f"{type(self).__name__}: parameters out of range ({named}); need a1, a3, a5, a7, "
                f"a9 >= 0, exponents in (0, {_MAX_EXPONENT:g}], 0 < upsilon <= 10, "
                f"1 <= omega <= {_MAX_OMEGA}, 0 < zeta <= {_MAX_EXPONENT:g}"
            )

    # -- scoring ----------------------------------------------------------------------------
    def _prepare(self, dataset: TerrainDataset) -> TerrainDataset:
        return dataset

    def patch_scores(self, X: TerrainDataset) -> np.ndarray:
        """R (eq. 3.3) of every patch, shape (E, 2): left and right rear wheel."""
        theta = self._theta()
        self._check_theta(theta)
        data = self._prepare(X)
        check_patches(data, min_points=self._min_points)
        r = _kernel.patch_scores(
            data.points,
            data.offsets,
            np.ascontiguousarray(theta[:10]),
            float(theta[_UPSILON]),
            int(round(theta[_OMEGA])),
            float(self._max_dxy),
            float(self._empty),
        )
        return r.reshape(-1, 2)

    def decision_function(self, X: TerrainDataset) -> np.ndarray:
        """R_combined (eq. 3.5) per event."""
        r = self.patch_scores(X)
        zeta = float(self._theta()[_ZETA])
        return signed_power(r[:, 0], zeta) + signed_power(r[:, 1], zeta)

    def predict(self, X: TerrainDataset) -> np.ndarray:
        """True where R_combined > mu (rugged)."""
        return self.decision_function(X) > self._mu()

    def score(self, X: TerrainDataset, y=None, sample_weight=None) -> float:
        """The area under the ROC curve of R_combined against the labels (``y``, default
        ``X.ruggedness >= positive_threshold``): how well the score ranks rugged events above smooth
        ones, whatever mu. The thesis's objective at mu is :func:`thesis_objective` (scorer:
        :func:`thesis_scorer`)."""
        truth = X.labels(self.positive_threshold) if y is None else np.asarray(y, dtype=bool)
        return float(roc_auc_score(truth, self.decision_function(X), sample_weight=sample_weight))

    # -- learning ---------------------------------------------------------------------------
    def fit(self, X: TerrainDataset, y=None, *, warm_start: bool = False):
        """Coordinate descent (3.7) on ``X``'s events; ``y`` (bool) overrides the labels
        ``X.ruggedness >= positive_threshold``. ``warm_start`` starts from the fitted parameters."""
        data, truth = self._fit_inputs(X, y)
        pairs = _kernel.PairTerms(data.points, data.offsets, float(self._max_dxy))
        return self._fit_pairs(data, truth, pairs, warm_start=warm_start)

    def _fit_inputs(self, X: TerrainDataset, y):
        self._validate_fit_params()
        data = self._prepare(X)
        check_patches(data, min_points=self._min_points)
        truth = X.labels(self.positive_threshold) if y is None else np.asarray(y, dtype=bool)
        if len(truth) != len(X):
            raise ParameterError(f"{len(truth)} labels for {len(X)} events")
        best_threshold(
            np.zeros(len(truth)), truth, self.lam
        )  # refuses one-class labels before any work
        return data, truth

    def _fit_pairs(self, data: TerrainDataset, truth: np.ndarray, pairs, *, warm_start: bool):
        """The search over pre-computed pairs, then mu from the exact scores of the winner."""
        theta = self._theta().copy() if warm_start else self._initial_theta()
        self._check_theta(theta)
        increments = np.asarray(
            self.increments if self.increments is not None else DEFAULT_INCREMENTS, float
        )
        rng = np.random.default_rng(self.random_state)
        cache: dict[tuple, np.ndarray] = {}

        def evaluate(t):
            key = tuple(t[:_ZETA])
            if key not in cache:
                cache.clear()
                a = np.ascontiguousarray(t[:10])
                penalty = pairs.penalty(a)
                cache[key] = pairs.scores(
                    penalty, a, float(t[_UPSILON]), int(round(t[_OMEGA])), float(self._empty)
                ).reshape(-1, 2)
            r = cache[key]
            combined = signed_power(r[:, 0], t[_ZETA]) + signed_power(r[:, 1], t[_ZETA])
            return best_threshold(combined, truth, self.lam, best_cut=True)

        best = evaluate(theta)
        free = list(self._free)
        total = self.n_sweeps * len(free) * 2
        done = 0
        history = [best[0]]
        for _ in range(self.n_sweeps):
            for k in rng.permutation(free):
                for sign in (-1.0, 1.0):
                    trial = theta.copy()
                    trial[k] += sign * increments[k]
                    done += 1
                    if self._valid(trial):
                        result = evaluate(trial)
                        if (result[0], result[4]) > (best[0], best[4]):  # ties: the ROC area
                            theta, best = trial, result
                    if self.progress is not None:
                        self.progress(done, total, f"best {best[0]:.4f}")
            increments = increments * 0.5
            history.append(best[0])
        self.theta_ = theta
        self.omega_ = int(round(theta[_OMEGA]))
        r = _kernel.patch_scores(
            data.points,
            data.offsets,
            np.ascontiguousarray(theta[:10]),
            float(theta[_UPSILON]),
            self.omega_,
            float(self._max_dxy),
            float(self._empty),
        ).reshape(-1, 2)
        combined = signed_power(r[:, 0], theta[_ZETA]) + signed_power(r[:, 1], theta[_ZETA])
        self.objective_, self.mu_, self.tp_rate_, self.fp_rate_ = best_threshold(
            combined, truth, self.lam
        )
        self.history_ = np.asarray(history)
        self.n_train_events_ = len(truth)
        self.n_train_positives_ = int(truth.sum())
        self.classes_ = np.array([False, True])
        return self

    def _validate_fit_params(self) -> None:
        if not self.lam >= 0:
            raise ParameterError(f"lam must be >= 0, got {self.lam}")
        if not self.positive_threshold > 0:
            raise ParameterError(
                f"positive_threshold must be > 0 (SI, 1/s), got {self.positive_threshold}"
            )
        if int(self.n_sweeps) != self.n_sweeps or self.n_sweeps < 0:
            raise ParameterError(f"n_sweeps must be a whole number >= 0, got {self.n_sweeps}")
        if self.increments is not None and np.shape(self.increments) != (13,):
            raise ParameterError(f"increments must hold 13 values ({', '.join(PARAM_NAMES)})")
        if self.progress is not None and not callable(self.progress):
            raise ParameterError("progress must be a callable(done, total, what) or None")

    def learned_parameters(self) -> dict[str, float]:
        """The 13 parameters and mu, by name (fitted when fitted, else as constructed)."""
        theta = self._theta()
        out = {n: float(v) for n, v in zip(PARAM_NAMES, theta)}
        out["omega"] = int(round(theta[_OMEGA]))
        out["mu"] = self._mu()
        return out


def fit_best_of(model: _PairwiseRoughness, X: TerrainDataset, seeds, y=None) -> _PairwiseRoughness:
    """Restarts: fit a clone of ``model`` for each ``random_state`` in ``seeds`` (the order in which
    each sweep visits the parameters) and return the one with the highest training objective, ties
    broken by the training ROC area -- chosen on ``X`` alone. The pairs are built once for all.
    ``restarts_`` of the winner lists (seed, objective, ROC area) of every restart."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ParameterError("fit_best_of needs at least one seed")
    data, truth = model._fit_inputs(X, y)
    pairs = _kernel.PairTerms(data.points, data.offsets, float(model._max_dxy))
    best, best_key, tried = None, None, []
    for seed in seeds:
        fitted = (
            clone(model)
            .set_params(random_state=seed)
            ._fit_pairs(data, truth, pairs, warm_start=False)
        )
        area = best_threshold(fitted.decision_function(X), truth, fitted.lam, best_cut=True)[4]
        tried.append((seed, float(fitted.objective_), float(area)))
        if best_key is None or (fitted.objective_, area) > best_key:
            best, best_key = fitted, (fitted.objective_, area)
    best.restarts_ = tried
    return best


class RoughnessClassifier(_PairwiseRoughness):
    """Self-supervised laser roughness classifier (thesis eqs. 3.3-3.5) with the 3.7 learner.

    Parameters
    ----------
    a : 10 floats
        a1..a10 of eq. 3.4 (SI inputs); used as given until ``fit``, which starts from them.
    upsilon, omega, zeta, mu : the weight base (3.3), how many pair scores count, the
    wheel-combining
        power (3.5) and the decision threshold.
    lam, positive_threshold : the objective ``TP - lam * FP`` and the positive ruggedness (1/s).
    n_sweeps, increments : the coordinate descent's fixed number of sweeps and initial steps I.
    random_state : seeds the order in which each sweep visits the 13 parameters.
    progress : ``progress(done, total, what)`` (:mod:`learn2drive.progress`) after every candidate,
        ``what`` the best objective so far; or None.

    Examples
    --------
    >>> import numpy as np
    >>> from learn2drive.terrain import RoughnessClassifier, TerrainDataset
    >>> flat = np.zeros((3, 6)); flat[:, 0] = [0.0, 0.1, 0.2]
    >>> bump = flat.copy(); bump[1, 2] = 0.05
    >>> data = TerrainDataset.from_patches([flat, bump], [flat, flat], ruggedness=[0.0, 1.0])
    >>> clf = RoughnessClassifier(a=(1, 1, 0, 1, 0, 1, 0, 1, 0, 1), omega=1, mu=0.01)
    >>> clf.predict(data).tolist()
    [False, True]
    """

    def __init__(
        self,
        *,
        a=DEFAULT_A,
        upsilon: float = 1.1,
        omega: int = 10,
        zeta: float = 1.0,
        mu: float = 0.0,
        lam: float = THESIS_FIT["lam"],
        positive_threshold: float = THESIS_FIT["positive_threshold"],
        n_sweeps: int = 6,
        increments=None,
        random_state: int | None = 0,
        progress=None,
    ):
        self.a = a
        self.upsilon = upsilon
        self.omega = omega
        self.zeta = zeta
        self.mu = mu
        self.lam = lam
        self.positive_threshold = positive_threshold
        self.n_sweeps = n_sweeps
        self.increments = increments
        self.random_state = random_state
        self.progress = progress

    def _initial_theta(self) -> np.ndarray:
        a = np.asarray(self.a, dtype=np.float64)
        if a.shape != (10,):
            raise ParameterError(
                f"a must hold the 10 coefficients a1..a10 of eq. 3.4, got shape {a.shape}"
            )
        return np.r_[a, float(self.upsilon), float(self.omega), float(self.zeta)]
