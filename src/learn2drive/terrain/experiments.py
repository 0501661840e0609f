"""The experiments of thesis 3.8 (and the online-learning proposal of 3.9) as plain result objects.

No printing, no plotting: each function takes data and settings and returns numbers and curves;
:mod:`learn2drive.terrain.figures` draws them and the CLI wires both to files.

Figs. 3.5 and 3.6 on the simulator (:func:`thesis_run`, :data:`THESIS_EXPERIMENT`). The thesis
(3.8.1) explains why its closest laser loses: it is the least noisy, but "certain small obstacles
are harder to detect with the lower perceptual resolution of a single laser". So the world's lasers
are Stanley's five at 1 degree between beams, and the patches 10 cm around each wheel's line: about
100 points per event, near the thesis's 77-88. One laser misses small rocks that the five together
see; the all-lasers test sees them too but drowns in the height offsets between lasers that scanned
the ground at different times, which the classifier's learned elapsed-time penalty (a3 > 0)
discounts. How the settings were chosen, and every seed scored with them, failures included:
docs/presets.md.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from sklearn.metrics import roc_auc_score, roc_curve

from learn2drive import savefile
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.io import MILE
from learn2drive.progress import Progress, labelled
from learn2drive.shock import RoughnessMap, extract_shock
from learn2drive.terrain.baseline import ZDifferenceClassifier
from learn2drive.terrain.classifier import RoughnessClassifier, fit_best_of
from learn2drive.terrain.dataset import THESIS_POSITIVE_THRESHOLD, TerrainDataset, g_per_mph
from learn2drive.terrain.labelling import THESIS_LABELS, LabelConfig, label_drive
from learn2drive.terrain.settings import THESIS_EXPERIMENT


@dataclasses.dataclass
class Stretch:
    """One labelled stretch: the terrain dataset and the road's roughness map for replays."""

    dataset: TerrainDataset
    road: RoughnessMap
    name: str

    def save(self, folder) -> Path:
        """``NAME-road.npz`` (the road map), then ``NAME.npz`` (the dataset) in ``folder``, each a
        versioned learn2drive file written whole or not at all; the dataset's meta is what a resumed
        experiment checks, so it goes last."""
        folder = Path(folder)
        road = {"position": self.road.position, "roughness": self.road.roughness}
        if self.road.limit is not None:
            road["limit"] = self.road.limit
        savefile.write_npz(
            folder / f"{self.name}-road.npz", savefile.TERRAIN_ROAD, road, compressed=True
        )
        self.dataset.save(folder / f"{self.name}.npz")
        return folder

    @classmethod
    def load(cls, folder, name: str) -> Stretch:
        folder = Path(folder)
        road_path = folder / f"{name}-road.npz"
        road, _ = savefile.read_npz(road_path, savefile.TERRAIN_ROAD, _ROAD_MEMBERS)
        road_map = RoughnessMap(
            road["position"], road["roughness"], limit=road.get("limit"), source=str(road_path)
        )
        return cls(TerrainDataset.load(folder / f"{name}.npz"), road_map, name)


_ROAD_MEMBERS = {
    "position": savefile.Member("f", (None,)),
    "roughness": savefile.Member("f", (None,)),
    "limit": savefile.Member("f", (None,), finite=False, optional=True),
}


def road_map(drive) -> RoughnessMap:
    """The road as chapter 2 maps it (0.3-12 Hz shock / speed by position), for replays."""
    return RoughnessMap.from_shock(extract_shock(drive, preset="thesis"))


def prepare_stretch(
    route: str,
    miles: float,
    seed: int,
    *,
    lasers: int = 2,
    resolution_deg: float = 0.5,
    config: LabelConfig = THESIS_LABELS,
    progress: Progress | None = None,
) -> Stretch:
    """Simulate ``miles`` of ``route`` with ``seed`` and ``lasers`` roof lasers of
    ``resolution_deg`` between beams (:func:`~learn2drive.sim.sensors.laser_set`), and label it.
    With the vehicle's own track (``config.track`` None) the simulator casts only the beams that
    may land within ``config.radius`` of a rear wheel's path: the dataset is the same bit for bit
    but for ``meta["points_seen"]``, the returns the labeller was given."""
    from learn2drive.sim import laser_set, simulate

    drive = simulate(
        route=route,
        miles=miles,
        seed=seed,
        lasers=laser_set(int(lasers), float(resolution_deg)),
        lasers_near_wheels=config.radius if config.track is None else None,
        progress=labelled(progress, "simulate"),
    )
    track = drive.meta["config"].vehicle.track_m if "config" in drive.meta else None
    data = label_drive(
        drive,
        dataclasses.replace(config, track=config.track or track),
        progress=labelled(progress, "label"),
    )
    data.meta.update(
        {
            "route_name": route,
            "seed": int(seed),
            "miles_requested": float(miles),
            "laser_resolution_deg": float(resolution_deg),
        }
    )
    return Stretch(data, road_map(drive), f"{route}-{miles:g}mi-seed{seed}")


# -- fig. 3.3: z difference of two scans of flat ground against the time between them -------------
@dataclasses.dataclass
class ZDriftResult:
    """Mean |dz| of close point pairs on smooth ground, binned by the time between their scans."""

    dt_bins: np.ndarray  # bin centres, s
    mean_dz: np.ndarray  # m
    count: np.ndarray
    slope: float  # m per s, least squares through the bins up to fit_upto_s (weighted by count)
    intercept: float
    pairs: int
    fit_upto_s: float


def z_drift(
    data: TerrainDataset,
    *,
    max_dxy: float = 0.05,
    bin_s: float = 0.25,
    smooth_quantile: float = 0.5,
    max_patches: int = 4000,
    fit_upto_s: float = 2.0,
    seed: int = 0,
) -> ZDriftResult:
    """Fig. 3.3 from labelled patches: pairs closer than ``max_dxy`` in x-y, in events whose
    ruggedness is below the ``smooth_quantile`` (flat ground), |dz| against |dtau|. The line is fit
    up to ``fit_upto_s``: beyond, a pose estimate held to the truth (the simulator's pull to zero,
    Stanley's GPS) stops the error from growing."""
    if not (max_dxy > 0 and bin_s > 0 and 0 < smooth_quantile <= 1):
        raise ParameterError("max_dxy and bin_s must be > 0, smooth_quantile in (0, 1]")
    smooth = np.flatnonzero(data.ruggedness <= np.quantile(data.ruggedness, smooth_quantile))
    rng = np.random.default_rng(seed)
    events = rng.choice(smooth, min(len(smooth), max(1, max_patches // 2)), replace=False)
    dts, dzs = [], []
    for e in np.sort(events):
        for wheel in ("left", "right"):
            p = data.patch(int(e), wheel)
            r, c = np.tril_indices(len(p), k=-1)
            dxy = np.hypot(p[r, 0] - p[c, 0], p[r, 1] - p[c, 1])
            dt = np.abs(p[r, 3] - p[c, 3])
            close = (dxy < max_dxy) & (dt > 0)
            dts.append(dt[close])
            dzs.append(np.abs(p[r, 2] - p[c, 2])[close])
    dt, dz = np.concatenate(dts), np.concatenate(dzs)
    if len(dt) < 2:
        raise DataFormatError(
            data.meta.get("source", "terrain dataset"),
            f"fewer than two point pairs closer than {max_dxy} m on smooth ground",
        )
    which = (dt // bin_s).astype(np.int64)
    count = np.bincount(which)
    total = np.bincount(which, weights=dz)
    used = count > 0
    centres = (np.arange(len(count)) + 0.5) * bin_s
    mean = np.where(used, total / np.maximum(count, 1), np.nan)
    fit = used & (centres <= fit_upto_s)
    if fit.sum() < 2:
        fit = used
    slope, intercept = np.polyfit(centres[fit], mean[fit], 1, w=np.sqrt(count[fit]))
    return ZDriftResult(
        centres[used],
        mean[used],
        count[used],
        float(slope),
        float(intercept),
        int(len(dt)),
        float(fit_upto_s),
    )


# -- fig. 3.5: ROC of the self-supervised classifier against both baselines -----------------------
@dataclasses.dataclass
class RocResult:
    """ROC curves on the test stretch, AUROC, the learning objective at each model's own mu, and a
    bootstrap band over the test events (:func:`roc_band`) for the TPR at :attr:`FPR_GRID`."""

    curves: dict[
        str, tuple[np.ndarray, np.ndarray]
    ]  # name -> (false-positive rate, true-positive rate)
    auroc: dict[str, float]
    tp_minus_5fp: dict[str, float]  # at the learned mu, on the test stretch
    tpr_at_fpr: dict[str, np.ndarray]  # true-positive rate at FPR_GRID
    params: dict[str, dict]
    train_objective: dict[str, float]
    n_test: int
    n_test_positive: int
    n_train: int
    n_train_positive: int
    threshold_g_per_mph: float
    band: RocBand | None = None

    FPR_GRID = np.linspace(0.0, 0.2, 21)

    def wins_everywhere(self, name: str = "self-supervised", upto: float = 0.2) -> bool:
        """Whether ``name``'s ROC lies above every other curve for FPR in [0, upto]: at least as
        high at every point of the grid (all curves start at 0 at FPR 0) and higher at every point
        past 0."""
        grid = self.FPR_GRID <= upto + 1e-12
        mine = self.tpr_at_fpr[name][grid]
        past0 = self.FPR_GRID[grid] > 0
        return all(
            np.all(mine >= other[grid]) and np.all(mine[past0] > other[grid][past0])
            for n, other in self.tpr_at_fpr.items()
            if n != name
        )

    def table(self) -> list[dict]:
        rows = []
        for n in self.curves:
            row = {
                "method": n,
                "auroc": self.auroc[n],
                "tp_minus_5fp_test": self.tp_minus_5fp[n],
                "tp_minus_5fp_train": self.train_objective[n],
            }
            for j in range(0, len(self.FPR_GRID), 5):
                f = self.FPR_GRID[j]
                row[f"tpr@fpr={f:.2f}"] = float(self.tpr_at_fpr[n][j])
                if self.band is not None:
                    lo, hi = self.band.tpr[n]
                    row[f"band@fpr={f:.2f}"] = f"{lo[j]:.3f}-{hi[j]:.3f}"
            rows.append(row)
        return rows


@dataclasses.dataclass
class RocBand:
    """A paired bootstrap over the test events: positives and negatives resampled with replacement
    (their counts kept), the same resample scoring every model. ``tpr[name]`` is the (lower, upper)
    ``level`` interval of the TPR at :attr:`RocResult.FPR_GRID`; ``difference[other]`` that of
    TPR(``reference``) - TPR(``other``); ``wins`` the share of resamples in which ``reference`` is
    above every other model for FPR 0-20 % (:meth:`RocResult.wins_everywhere` on each one)."""

    tpr: dict[str, tuple[np.ndarray, np.ndarray]]
    difference: dict[str, tuple[np.ndarray, np.ndarray]]
    reference: str
    wins: float
    resamples: int
    level: float
    seed: int

    def not_below(self, upto: float = 0.2) -> bool:
        """Whether no other model is above ``reference`` beyond the band anywhere for FPR in
        [0, upto]: at every grid point the interval of the difference reaches 0 or above."""
        grid = RocResult.FPR_GRID <= upto + 1e-12
        return all(bool(np.all(hi[grid] >= 0)) for _, hi in self.difference.values())

    def above_fraction(self, upto: float = 0.2) -> float:
        """The share of grid points in (0, upto] where ``reference`` is above every other model
        beyond the band (the interval of each difference lies wholly above 0)."""
        grid = (RocResult.FPR_GRID > 0) & (RocResult.FPR_GRID <= upto + 1e-12)
        above = np.all([lo[grid] > 0 for lo, _ in self.difference.values()], axis=0)
        return float(np.mean(above))


def _tpr_at(fpr, tpr, grid):
    """The best true-positive rate reachable at each false-positive rate (step ROC, no
    interpolation)."""
    return np.array([tpr[fpr <= g + 1e-12].max() for g in grid])


def tpr_at_fpr(positive: np.ndarray, negative: np.ndarray, grid) -> np.ndarray:
    """:func:`_tpr_at` of the ROC of these scores (rows: one set of scores each): at FPR ``g`` at
    most k = floor(g N) negatives may score at or above the threshold, so the best TPR is the share
    of positives above the (k + 1)-th highest negative score."""
    positive, negative = np.atleast_2d(positive), np.atleast_2d(negative)
    n_neg = negative.shape[1]
    k = np.floor((np.asarray(grid) + 1e-12) * n_neg).astype(np.int64)
    ranked = -np.sort(-negative, axis=1)
    out = np.ones((len(positive), len(k)))
    inside = k < n_neg
    cut = ranked[:, k[inside]]  # (rows, grid points)
    out[:, inside] = (positive[:, :, None] > cut[:, None, :]).mean(axis=1)
    return out


def roc_band(
    scores: dict[str, np.ndarray],
    truth: np.ndarray,
    *,
    reference: str = "self-supervised",
    resamples: int = 500,
    level: float = 0.95,
    seed: int = 0,
    upto: float = 0.2,
) -> RocBand:
    """The bootstrap band of the TPR at :attr:`RocResult.FPR_GRID` over events (:class:`RocBand`):
    how far a curve moves when the test stretch had held other events like these, so that a gap of
    one event at FPR 0 shows as what it is."""
    if int(resamples) != resamples or resamples < 2:
        raise ParameterError(f"resamples must be a whole number >= 2, got {resamples}")
    if not 0 < level < 1:
        raise ParameterError(f"level must be in (0, 1), got {level}")
    truth = np.asarray(truth, bool)
    pos, neg = np.flatnonzero(truth), np.flatnonzero(~truth)
    rng = np.random.default_rng(seed)
    take_pos = pos[rng.integers(0, len(pos), (int(resamples), len(pos)))]
    take_neg = neg[rng.integers(0, len(neg), (int(resamples), len(neg)))]
    grid = RocResult.FPR_GRID
    draws = {
        n: tpr_at_fpr(np.asarray(s)[take_pos], np.asarray(s)[take_neg], grid)
        for n, s in scores.items()
    }
    q = [(1 - level) / 2, (1 + level) / 2]

    def interval(x):
        lo, hi = np.quantile(x, q, axis=0)
        return lo, hi

    mine = draws[reference]
    within = grid <= upto + 1e-12
    past0 = grid[within] > 0
    wins = np.ones(int(resamples), bool)
    for n, other in draws.items():
        if n != reference:
            d = mine[:, within] - other[:, within]
            wins &= np.all(d >= 0, axis=1) & np.all(d[:, past0] > 0, axis=1)
    return RocBand(
        {n: interval(x) for n, x in draws.items()},
        {n: interval(mine - x) for n, x in draws.items() if n != reference},
        reference,
        float(wins.mean()),
        int(resamples),
        float(level),
        int(seed),
    )


def fit_models(
    train: TerrainDataset,
    *,
    seed: int = 0,
    n_sweeps: int = 6,
    restarts: int = 1,
    threshold: float = THESIS_POSITIVE_THRESHOLD,
    progress: Progress | None = None,
) -> dict:
    """The self-supervised classifier and the two z-difference baselines, each fit on ``train``;
    with ``restarts`` > 1 each model is fit from the visiting orders ``seed .. seed + restarts - 1``
    and keeps its best by the training objective
    (:func:`~learn2drive.terrain.classifier.fit_best_of`), the baselines exactly as the
    self-supervised model."""
    if int(restarts) != restarts or restarts < 1:
        raise ParameterError(f"restarts must be a whole number >= 1, got {restarts}")
    common = dict(positive_threshold=threshold, random_state=seed, n_sweeps=n_sweeps)
    models = {
        "self-supervised": RoughnessClassifier(**common, progress=progress),
        "z-difference, all lasers": ZDifferenceClassifier(**common, lasers="all"),
        "z-difference, closest laser": ZDifferenceClassifier(**common, lasers="closest"),
    }
    if restarts == 1:
        return {name: model.fit(train) for name, model in models.items()}
    seeds = range(int(seed), int(seed) + int(restarts))
    return {name: fit_best_of(model, train, seeds) for name, model in models.items()}


def roc_experiment(
    models: dict,
    train: TerrainDataset,
    test: TerrainDataset,
    *,
    threshold: float = THESIS_POSITIVE_THRESHOLD,
    resamples: int = 500,
    seed: int = 0,
) -> RocResult:
    """Score ``test`` with every fitted model: ROC, AUROC, TP - 5 FP at the learned mu, and the
    bootstrap band over the test events (``resamples`` of them, seeded; 0: none)."""
    truth = test.labels(threshold)
    if truth.all() or not truth.any():
        raise DataFormatError(
            test.meta.get("source", "test stretch"),
            "the test stretch needs positive and negative "
            f"events at {g_per_mph(threshold):.4f} G/mph",
        )
    curves, auroc, objective, at, params, train_obj, scores = {}, {}, {}, {}, {}, {}, {}
    for name, model in models.items():
        score = scores[name] = model.decision_function(test)
        fpr, tpr, _ = roc_curve(truth, score)
        curves[name] = (fpr, tpr)
        auroc[name] = float(roc_auc_score(truth, score))
        pred = score > model.mu_
        objective[name] = float(pred[truth].mean() - model.lam * pred[~truth].mean())
        at[name] = _tpr_at(fpr, tpr, RocResult.FPR_GRID)
        params[name] = model.learned_parameters()
        train_obj[name] = float(model.objective_)
    pos_train = train.labels(threshold)
    return RocResult(
        curves,
        auroc,
        objective,
        at,
        params,
        train_obj,
        len(test),
        int(truth.sum()),
        len(train),
        int(pos_train.sum()),
        float(g_per_mph(threshold)),
        roc_band(scores, truth, resamples=resamples, seed=seed)
        if resamples and "self-supervised" in scores
        else None,
    )


def thin(data: TerrainDataset, max_points: int | None, seed: int) -> TerrainDataset:
    """``data`` with at most ``max_points`` points per patch (seeded draw); None keeps them all."""
    return data if max_points is None else data.subsample(max_points, seed=seed)


@dataclasses.dataclass
class ThesisRun:
    """The train and test stretches of one setting, their datasets as fitted and scored, and the
    three fitted models: what figs. 3.5 and 3.6 are both computed from."""

    train_stretch: Stretch
    test_stretch: Stretch
    train: TerrainDataset
    test: TerrainDataset
    models: dict

    def roc(self) -> RocResult:
        return roc_experiment(self.models, self.train, self.test)

    def proactive(self) -> TradeoffResult:
        return proactive_experiment(
            self.train_stretch,
            self.test_stretch,
            self.train,
            self.test,
            self.models["self-supervised"],
        )


def thesis_run(
    settings: dict = THESIS_EXPERIMENT, *, progress: Progress | None = None
) -> ThesisRun:
    """Simulate and label the train and test stretches of ``settings`` (keys of
    :data:`THESIS_EXPERIMENT`), subsample them and fit the three models on the train stretch."""
    config = dataclasses.replace(THESIS_LABELS, radius=float(settings["radius"]))
    train_s, test_s = (
        prepare_stretch(
            *settings[k],
            lasers=settings["lasers"],
            resolution_deg=settings.get("resolution_deg", 0.5),
            config=config,
            progress=labelled(progress, k),
        )
        for k in ("train", "test")
    )
    seed = int(settings["fit_seed"])
    train, test = (thin(s.dataset, settings["max_points"], seed) for s in (train_s, test_s))
    models = fit_models(
        train, seed=seed, n_sweeps=settings["sweeps"], restarts=settings["restarts"]
    )
    return ThesisRun(train_s, test_s, train, test, models)


# -- fig. 3.6: shock against completion time, reactive only vs self-supervised proactive -----------
@dataclasses.dataclass
class TradeoffResult:
    """Completion time and L4 shock of each planner setting, normalised by the speed limits
    alone."""

    alpha_g: np.ndarray
    reactive_time: np.ndarray
    reactive_shock: np.ndarray
    proactive_time: np.ndarray
    proactive_shock: np.ndarray
    base_time_s: float
    base_l4: float
    predicted_ruggedness_g_per_mph: float
    rugged_fraction: float  # of the test route's mapped positions predicted rugged

    def reduction_at_equal_time(self) -> np.ndarray:
        """Per proactive setting: 1 - its shock / the reactive shock at the same completion time
        (reactive curve interpolated; NaN outside its time range)."""
        order = np.argsort(self.reactive_time)
        rt, rs = self.reactive_time[order], self.reactive_shock[order]
        inside = (self.proactive_time >= rt[0]) & (self.proactive_time <= rt[-1])
        ref = np.interp(self.proactive_time, rt, rs)
        return np.where(inside, 1.0 - self.proactive_shock / ref, np.nan)

    def best_cut(self) -> float:
        """The largest shock cut at equal completion time over the settings (NaN if none
        overlaps)."""
        red = self.reduction_at_equal_time()
        return float(np.nanmax(red)) if np.isfinite(red).any() else float("nan")

    def table(self) -> list[dict]:
        red = self.reduction_at_equal_time()
        return [
            {
                "alpha_g": float(a),
                "reactive_time": float(rt),
                "reactive_shock": float(rs),
                "proactive_time": float(pt),
                "proactive_shock": float(ps),
                "shock_cut_at_equal_time": float(r),
            }
            for a, rt, rs, pt, ps, r in zip(
                self.alpha_g,
                self.reactive_time,
                self.reactive_shock,
                self.proactive_time,
                self.proactive_shock,
                red,
            )
        ]


def rugged_roughness(
    road: RoughnessMap, data: TerrainDataset, rugged, event_length: float
) -> float:
    """The mean of the road's peak ruggedness (1/s) over events called rugged: what the proactive
    planner expects to feel on a patch predicted rugged."""
    rugged = np.asarray(rugged, bool)
    if not rugged.any():
        raise DataFormatError(
            data.meta.get("source", "terrain dataset"), "no event is predicted rugged"
        )
    peaks = []
    for start in data.distance[rugged]:
        seg = (road.position >= start) & (road.position < start + event_length)
        if seg.any():
            peaks.append(road.roughness[seg].max())
    return float(np.mean(peaks))


def tradeoff_experiment(
    road: RoughnessMap,
    test: TerrainDataset,
    rugged,
    *,
    predicted_ruggedness: float,
    alphas_g=(0.05, 0.075, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.5),
    beta_mph_s: float = 1.0,
) -> TradeoffResult:
    """Replay the test road with the reactive planner alone and with the proactive cap added, for
    each tolerated shock alpha (beta fixed), both normalised by the speed limits alone."""
    from learn2drive.speed import VelocityPlanner, replay
    from learn2drive.terrain.proactive import predicted_roughness, replay_proactive

    event_length = float(test.meta.get("event_length_m", 1.5))
    here = predicted_roughness(road, test.distance, event_length, rugged)
    base = replay(road, None)
    rt, rs, pt, ps = [], [], [], []
    for a in alphas_g:
        planner = VelocityPlanner.from_thesis_units(a, beta_mph_s)
        r = replay(road, planner)
        p = replay_proactive(road, planner, here, predicted_ruggedness=predicted_ruggedness)
        rt.append(r.completion_time / base.completion_time)
        rs.append(r.l4 / base.l4)
        pt.append(p.completion_time / base.completion_time)
        ps.append(p.l4 / base.l4)
    return TradeoffResult(
        np.asarray(alphas_g, float),
        np.array(rt),
        np.array(rs),
        np.array(pt),
        np.array(ps),
        base.completion_time,
        base.l4,
        float(g_per_mph(predicted_ruggedness)),
        float(here.mean()),
    )


def proactive_experiment(
    train_stretch: Stretch,
    test_stretch: Stretch,
    train: TerrainDataset,
    test: TerrainDataset,
    classifier,
) -> TradeoffResult:
    """Fig. 3.6 for a fitted classifier: the ruggedness a patch predicted rugged brings is learned
    on the train stretch (:func:`rugged_roughness`), then the test road is replayed reactive only
    and proactive."""
    event_length = float(train.meta.get("event_length_m", 1.5))
    expected = rugged_roughness(train_stretch.road, train, classifier.predict(train), event_length)
    return tradeoff_experiment(
        test_stretch.road, test, classifier.predict(test), predicted_ruggedness=expected
    )


# -- online learning: held-out score against miles driven ------------------------------------------
@dataclasses.dataclass
class OnlineResult:
    miles: np.ndarray
    auroc: np.ndarray  # on the held-out stretch (NaN before the first update)
    tp_minus_5fp: np.ndarray
    positives_seen: np.ndarray
    updates: np.ndarray


def online_experiment(
    train: TerrainDataset,
    test: TerrainDataset,
    *,
    batch_miles: float = 1.0,
    threshold: float = THESIS_POSITIVE_THRESHOLD,
    seed: int = 0,
    update_every: int = 1000,
    progress: Progress | None = None,
) -> OnlineResult:
    """Stream ``train`` in batches of ``batch_miles`` (in driving order) into an
    :class:`~learn2drive.terrain.online.OnlineRoughnessLearner`; after each batch score ``test``."""
    from learn2drive.terrain.online import OnlineRoughnessLearner

    if not batch_miles > 0:
        raise ParameterError(f"batch_miles must be > 0, got {batch_miles}")
    learner = OnlineRoughnessLearner(
        RoughnessClassifier(positive_threshold=threshold, random_state=seed),
        update_every=update_every,
    )
    truth = test.labels(threshold)
    order = np.argsort(train.distance, kind="stable")
    d0 = train.distance[order[0]]
    which = ((train.distance[order] - d0) // (batch_miles * MILE)).astype(np.int64)
    out = {k: [] for k in ("miles", "auroc", "tp", "pos", "updates")}
    seen_pos = 0
    batches = np.unique(which)
    for i, b in enumerate(batches):
        batch = train.take(order[which == b])
        learner.partial_fit(batch)
        seen_pos += int(batch.labels(threshold).sum())
        out["miles"].append(float((batch.distance.max() - d0) / MILE))
        if learner.fitted:
            score = learner.decision_function(test)
            pred = score > learner.classifier.mu_
            out["auroc"].append(float(roc_auc_score(truth, score)))
            out["tp"].append(
                float(pred[truth].mean() - learner.classifier.lam * pred[~truth].mean())
            )
        else:
            out["auroc"].append(np.nan)
            out["tp"].append(np.nan)
        out["pos"].append(seen_pos)
        out["updates"].append(learner.n_updates_)
        if progress is not None:
            progress(i + 1, len(batches))
    return OnlineResult(
        np.array(out["miles"]),
        np.array(out["auroc"]),
        np.array(out["tp"]),
        np.array(out["pos"]),
        np.array(out["updates"]),
    )


# -- updates over successive drives: held-out AUROC against miles learned (issue 19) ---------------
def weighted_auroc(score, truth, weight) -> float:
    """The area under the ROC curve with a weight per event (ties count half): the chance that a
    positive drawn by weight outscores a negative drawn by weight."""
    score, truth, weight = np.asarray(score, float), np.asarray(truth, bool), np.asarray(weight)
    neg, wn = score[~truth], weight[~truth]
    order = np.argsort(neg, kind="stable")
    neg, cum = neg[order], np.r_[0.0, np.cumsum(wn[order])]
    pos, wp = score[truth], weight[truth]
    below = cum[np.searchsorted(neg, pos, side="left")]
    upto = cum[np.searchsorted(neg, pos, side="right")]
    total = wp.sum() * cum[-1]
    return float(np.sum(wp * 0.5 * (below + upto)) / total) if total > 0 else np.nan


def block_bootstrap_weights(distance, *, block_m: float, n_boot: int, seed: int = 0) -> np.ndarray:
    """(n_boot, events) weights of a bootstrap over blocks of ``block_m`` metres of road: events of
    one rough patch fall, and are resampled, together (``block_m`` 0: each event on its own)."""
    distance = np.asarray(distance, float)
    if block_m > 0:
        block = np.unique(
            ((distance - distance.min()) // block_m).astype(np.int64), return_inverse=True
        )[1]
    else:
        block = np.arange(len(distance))
    n_blocks = int(block.max()) + 1
    rng = np.random.default_rng(seed)
    drawn = rng.integers(0, n_blocks, size=(int(n_boot), n_blocks))
    counts = np.stack([np.bincount(d, minlength=n_blocks) for d in drawn])
    return counts[:, block].astype(np.float64)


@dataclasses.dataclass
class UpdateResult:
    """The classifier after each update (one per drive learned), scored on one fixed held-out drive.

    ``auroc_band`` and ``gain_band`` are 95 % bootstrap intervals over blocks of ``block_m`` metres
    of the held-out drive (the same draws for every update, so the gain's band is paired).
    """

    drives: list[str]
    miles: np.ndarray  # learned so far, after each update
    events: np.ndarray
    positives: np.ndarray
    auroc: np.ndarray
    auroc_band: np.ndarray  # (updates, 2)
    tp_minus_5fp: np.ndarray  # on the held-out drive, at each update's mu
    train_objective: np.ndarray
    gain: float  # last AUROC - first
    gain_band: np.ndarray  # (2,)
    test: str
    n_test: int
    n_test_positive: int
    block_m: float
    n_boot: int

    def table(self) -> list[dict]:
        return [
            {
                "drive": d,
                "miles_learned": float(m),
                "events": int(e),
                "positives": int(p),
                "auroc": float(a),
                "auroc_lo": float(b[0]),
                "auroc_hi": float(b[1]),
                "tp_minus_5fp": float(t),
                "train_objective": float(o),
            }
            for d, m, e, p, a, b, t, o in zip(
                self.drives,
                self.miles,
                self.events,
                self.positives,
                self.auroc,
                self.auroc_band,
                self.tp_minus_5fp,
                self.train_objective,
            )
        ]


def _miles(data: TerrainDataset) -> float:
    return float(data.meta.get("miles_requested", np.ptp(data.distance) / MILE))


def update_experiment(
    drives: list[TerrainDataset],
    test: TerrainDataset,
    *,
    learner=None,
    threshold: float = THESIS_POSITIVE_THRESHOLD,
    seed: int = 0,
    block_m: float = 50.0,
    n_boot: int = 1000,
    progress=None,
) -> UpdateResult:
    """Learn the ``drives`` one after the other with ``learner`` (an
    :class:`~learn2drive.terrain.online.OnlineRoughnessLearner`; by default one that updates after
    every drive) and score the fixed held-out drive ``test`` after each: what ``learn --update``
    gains from more miles. Every drive must bring an update (else it is refused)."""
    from learn2drive.terrain.online import OnlineRoughnessLearner

    if not drives:
        raise ParameterError("update_experiment needs at least one drive")
    truth = test.labels(threshold)
    if truth.all() or not truth.any():
        raise DataFormatError(
            test.meta.get("source", "held-out drive"),
            f"needs positive and negative events at {g_per_mph(threshold):.4f} G/mph",
        )
    if learner is None:
        learner = OnlineRoughnessLearner(
            RoughnessClassifier(positive_threshold=threshold, random_state=seed), update_every=1
        )
    weights = block_bootstrap_weights(test.distance, block_m=block_m, n_boot=n_boot, seed=seed)
    out = {k: [] for k in ("names", "miles", "events", "pos", "scores", "tp", "obj")}
    miles = events = positives = 0
    for i, drive in enumerate(drives):
        before = learner.n_updates_
        learner.partial_fit(drive)
        name = drive.meta.get("source", f"drive {i + 1}")
        if learner.n_updates_ == before:
            raise ParameterError(
                f"{name} brought no update ({learner.n_events_} events seen, update_every "
                f"{learner.update_every}, positives {int(drive.labels(threshold).sum())})"
            )
        miles += _miles(drive)
        events += len(drive)
        positives += int(drive.labels(threshold).sum())
        score = learner.decision_function(test)
        pred = score > learner.classifier.mu_
        out["names"].append(str(name))
        out["miles"].append(miles)
        out["events"].append(events)
        out["pos"].append(positives)
        out["scores"].append(score)
        out["tp"].append(float(pred[truth].mean() - learner.classifier.lam * pred[~truth].mean()))
        out["obj"].append(float(learner.classifier.objective_))
        if progress is not None:
            progress(i + 1, len(drives))
    auroc = np.array([roc_auc_score(truth, s) for s in out["scores"]])
    boot = np.array([[weighted_auroc(s, truth, w) for w in weights] for s in out["scores"]])
    band = np.nanpercentile(boot, [2.5, 97.5], axis=1).T
    gain_band = np.nanpercentile(boot[-1] - boot[0], [2.5, 97.5])
    return UpdateResult(
        out["names"],
        np.array(out["miles"]),
        np.array(out["events"]),
        np.array(out["pos"]),
        auroc,
        band,
        np.array(out["tp"]),
        np.array(out["obj"]),
        float(auroc[-1] - auroc[0]),
        gain_band,
        str(test.meta.get("source", "held-out drive")),
        len(test),
        int(truth.sum()),
        float(block_m),
        int(n_boot),
    )


#: The hard route the update experiment drives: the desert track with four times the rough zones per
#: mile, so that a quarter-mile drive holds tens of rugged events (the desert's 3 zones a mile leave
#: most quarter miles without one).
HARD_DESERT_ZONES_PER_MILE = 12.0


def update_drive(
    miles: float,
    seed: int,
    *,
    zones_per_mile: float = HARD_DESERT_ZONES_PER_MILE,
    settings: dict = THESIS_EXPERIMENT,
) -> TerrainDataset:
    """One labelled drive of the update experiment: ``miles`` of the desert route with
    ``zones_per_mile`` rough zones, route seed ``seed``, lasers and patches as ``settings``."""
    from learn2drive.sim import laser_set, simulate
    from learn2drive.sim.terrain import ROUTES

    route = dataclasses.replace(
        ROUTES["desert"], name="desert-hard", zones_per_mile=float(zones_per_mile)
    )
    drive = simulate(
        route=route,
        miles=miles,
        seed=seed,
        lasers=laser_set(int(settings["lasers"]), float(settings["resolution_deg"])),
    )
    track = drive.meta["config"].vehicle.track_m if "config" in drive.meta else None
    config = dataclasses.replace(THESIS_LABELS, radius=float(settings["radius"]))
    data = label_drive(drive, dataclasses.replace(config, track=config.track or track))
    data.meta.update(
        {
            "source": f"desert-hard-{miles:g}mi-seed{seed}",
            "route_name": "desert-hard",
            "zones_per_mile": float(zones_per_mile),
            "seed": int(seed),
            "miles_requested": float(miles),
        }
    )
    return data
