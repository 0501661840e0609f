"""Chapter 3 (self-supervised terrain roughness) through :mod:`learn2drive.terrain.experiments`.

Two simulated stretches with roof lasers, one to learn on and one to test on (different routes or
seeds), are labelled by the IMU; the stretches and the fitted models are shared by the figures of
one run (:func:`_stretches`, :func:`_models`).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from learn2drive import terrain
from learn2drive.progress import reporter
from learn2drive.report import thesis
from learn2drive.report.experiments.common import save
from learn2drive.report.registry import Experiment, Outcome, Table, register

EXPERIMENTS = "learn2drive.terrain.experiments"
MODULES = (
    f"{EXPERIMENTS}:prepare_stretch",
    f"{EXPERIMENTS}:fit_models",
    "learn2drive.terrain.figures",
    "learn2drive.sim:simulate",
    "learn2drive.speed:replay",
)


#: ``reproduce``'s default ``--seed``: it runs the stretch and fit seeds of :func:`params` as they
#: stand (the full setting: :data:`~learn2drive.terrain.experiments.THESIS_EXPERIMENT`'s own);
#: another seed shifts them all by the difference.
BASE_SEED = 1


def params(quick: bool) -> dict:
    """Train and test stretches of one kind of route, as the thesis took miles 60-70 and 70-80 of
    one race route, labelled and fit as
    :data:`~learn2drive.terrain.experiments.THESIS_EXPERIMENT`: the full setting is that
    experiment (10 miles each), the one the slow test checks; the quick one, for the demo, is a
    mile each seen by 2 of the 5 lasers (the simulated lasers are most of its time; two still
    tell all lasers from the closest one), with fewer sweeps, points and restarts. Each stretch is
    ``[route, miles, seed]``: the seeds at the report's default seed (:data:`BASE_SEED`)."""
    common = {
        "lasers": terrain.THESIS_EXPERIMENT["lasers"],
        "resolution_deg": terrain.THESIS_EXPERIMENT["resolution_deg"],
        "radius": terrain.THESIS_EXPERIMENT["radius"],
        "resamples": 500,
    }
    if quick:
        return {
            "train": ["desert", 1.0, 11],
            "test": ["desert", 1.0, 12],
            **common,
            "lasers": 2,
            "sweeps": 2,
            "max_points": 32,
            "restarts": 1,
            "fit_seed": 1,
        }
    return {
        "train": list(terrain.THESIS_EXPERIMENT["train"]),
        "test": list(terrain.THESIS_EXPERIMENT["test"]),
        **common,
        "sweeps": terrain.THESIS_EXPERIMENT["sweeps"],
        "max_points": terrain.THESIS_EXPERIMENT["max_points"],
        "restarts": terrain.THESIS_EXPERIMENT["restarts"],
        "fit_seed": terrain.THESIS_EXPERIMENT["fit_seed"],
    }


@functools.lru_cache(maxsize=2)
def _stretches(
    train: tuple, test: tuple, lasers: int, resolution_deg: float, radius: float, seed: int
):
    """(train, test) stretches, simulated and labelled once for all the part's figures; the report's
    ``seed`` shifts each stretch's own (:data:`BASE_SEED`); train and test never share a drive."""
    import dataclasses

    config = dataclasses.replace(terrain.THESIS_LABELS, radius=radius)
    return tuple(
        terrain.experiments.prepare_stretch(
            spec[0],
            spec[1],
            spec[2] + seed - BASE_SEED,
            lasers=lasers,
            resolution_deg=resolution_deg,
            config=config,
            progress=reporter(f"{what} stretch"),
        )
        for what, spec in (("train", train), ("test", test))
    )


@functools.lru_cache(maxsize=2)
def _prepared(quick: bool, seed: int):
    """Stretches, subsampled datasets and the three fitted models of one setting."""

    p = params(quick)
    train_s, test_s = _stretches(
        tuple(p["train"]), tuple(p["test"]), p["lasers"], p["resolution_deg"], p["radius"], seed
    )
    fit_seed = p["fit_seed"] + seed - BASE_SEED
    train, test = (
        terrain.experiments.thin(s.dataset, p["max_points"], fit_seed) for s in (train_s, test_s)
    )
    models = terrain.experiments.fit_models(
        train,
        seed=fit_seed,
        n_sweeps=p["sweeps"],
        restarts=p["restarts"],
        progress=reporter("coordinate descent"),
    )
    models["self-supervised"].set_params(progress=None)
    return train_s, test_s, train, test, models


def _data(p: dict, seed: int) -> list[str]:
    (route, miles, s0), (test_route, test_miles, s1) = p["train"], p["test"]
    s0, s1 = s0 + seed - BASE_SEED, s1 + seed - BASE_SEED
    return [
        f"learn2drive.sim: train {route!r} {miles:g} mi seed {s0}, test {test_route!r} "
        f"{test_miles:g} mi seed {s1}, {p['lasers']} roof lasers at "
        f"{p['resolution_deg']:g} deg; patches {100 * p['radius']:g} cm around each rear wheel's "
        f"line, {p['max_points'] or 'all'} points per patch; {p['sweeps']} sweeps, best of "
        f"{p['restarts']} restart(s) on train"
    ]


def _table(title: str, rows: list[dict]) -> Table:
    cols = list(rows[0]) if rows else []
    return Table(title, cols, [[r[c] for c in cols] for r in rows])


def _label_metrics(train, test) -> dict:
    return {
        "positive_threshold_g_per_mph": float(terrain.g_per_mph(terrain.THESIS_POSITIVE_THRESHOLD)),
        "train_positive_pct": 100 * float(np.mean(train.labels(terrain.THESIS_POSITIVE_THRESHOLD))),
        "test_positive_pct": 100 * float(np.mean(test.labels(terrain.THESIS_POSITIVE_THRESHOLD))),
        "train_events": len(train),
        "test_events": len(test),
        "train_points": int(train.n_points),
        "test_points": int(test.n_points),
    }


def run_zdrift(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = terrain.figures

    p = params(quick)
    *_, test, _ = _prepared(quick, seed)
    res = terrain.experiments.z_drift(test, seed=seed)
    return Outcome(
        metrics={
            "slope_cm_per_s": 100 * res.slope,
            "intercept_cm": 100 * res.intercept,
            "pairs": res.pairs,
        },
        figures=[
            (
                save(figures.plot_z_drift(res), out, "zdrift"),
                "Fig. 3.3 counterpart: z difference of close point pairs on smooth "
                "ground vs the time between their scans (pose error grows with time).",
            )
        ],
        data=_data(p, seed),
    )


register(
    Experiment(
        name="terrain.fig3_3_zdrift",
        title="Pose error: z difference vs time between scans",
        thesis="Fig. 3.3",
        thesis_data="two scans of flat terrain by Stanley's lasers",
        run=run_zdrift,
        modules=MODULES,
        params=params,
    )
)


def run_roc(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = terrain.figures

    p = params(quick)
    _, _, train, test, models = _prepared(quick, seed)
    roc = terrain.experiments.roc_experiment(
        models, train, test, resamples=p["resamples"], seed=seed
    )
    band = roc.band
    metrics = _label_metrics(train, test)
    metrics["self_supervised_wins_fp_0_20"] = int(roc.wins_everywhere())
    metrics["self_supervised_not_below_band_fp_0_20"] = int(band.not_below())
    metrics["self_supervised_above_band_pct_of_fpr_0_20"] = 100 * band.above_fraction()
    metrics["self_supervised_wins_pct_of_resamples"] = 100 * band.wins
    for name, auc in roc.auroc.items():
        metrics[f"auroc {name}"] = auc
    grid = roc.FPR_GRID
    for name, tpr in roc.tpr_at_fpr.items():
        for f in (0.0, 0.1):
            j = int(np.argmin(np.abs(grid - f)))
            lo, hi = band.tpr[name]
            metrics[f"tpr@fpr={f:.2f} {name}"] = float(tpr[j])
            metrics[f"tpr@fpr={f:.2f} {name}, band low"] = float(lo[j])
            metrics[f"tpr@fpr={f:.2f} {name}, band high"] = float(hi[j])
    level = f"{100 * band.level:g} %"
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(figures.plot_roc_vs_baselines(roc), out, "roc"),
                "Fig. 3.5 counterpart: ROC of the self-supervised "
                "classifier and the z-difference test "
                "(all lasers, closest laser) on the test stretch; right: FPR 0-20 % with each "
                f"curve's {level} bootstrap band over test events ({band.resamples} resamples).",
            )
        ],
        tables=[_table("ROC summary on the test stretch", roc.table())],
        data=_data(p, seed),
        notes=[
            f"self-supervised above both baselines for FPR 0-20 % (point estimate): "
            f"{roc.wins_everywhere()}; in {100 * band.wins:.0f} % of {band.resamples} bootstrap "
            f"resamples of the test events; no baseline above it beyond the {level} band "
            f"anywhere in FPR 0-20 %: {band.not_below()}; above both beyond the band at "
            f"{100 * band.above_fraction():.0f} % of the FPR grid (0.01-0.20)"
        ],
    )


register(
    Experiment(
        name="terrain.fig3_5_roc",
        title="Rugged-terrain ROC: self-supervised vs the race's z-difference test",
        thesis="Fig. 3.5",
        thesis_data="miles 60-70 (train) and 70-80 (test) of the 2005 Grand Challenge route",
        run=run_roc,
        modules=MODULES,
        references=thesis.TERRAIN_ROC,
        params=params,
    )
)


def run_proactive(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = terrain.figures

    p = params(quick)
    train_s, test_s, train, test, models = _prepared(quick, seed)
    trade = terrain.experiments.proactive_experiment(
        train_s, test_s, train, test, models["self-supervised"]
    )
    cut = trade.reduction_at_equal_time()
    metrics = {
        "max_shock_reduction_pct": 100 * float(np.nanmax(cut)) if np.isfinite(cut).any() else None,
        "median_shock_reduction_pct": 100 * float(np.nanmedian(cut))
        if np.isfinite(cut).any()
        else None,
        "rugged_fraction_pct": 100 * trade.rugged_fraction,
        "predicted_ruggedness_g_per_mph": trade.predicted_ruggedness_g_per_mph,
    }
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(figures.plot_shock_time_tradeoff(trade), out, "proactive"),
                "Fig. 3.6 counterpart: L4 shock vs completion time (both "
                "relative to speed limits alone), reactive planner "
                "alone and with self-supervised proactive slowing.",
            )
        ],
        tables=[_table("reactive vs proactive, per alpha", trade.table())],
        data=_data(p, seed),
    )


register(
    Experiment(
        name="terrain.fig3_6_proactive",
        title="Proactive speed control vs reactive",
        thesis="Fig. 3.6",
        thesis_data="the 10-mile test section of the 2005 Grand Challenge route",
        run=run_proactive,
        modules=MODULES,
        references=thesis.TERRAIN_PROACTIVE,
        params=params,
    )
)


def online_params(quick: bool) -> dict:
    """The stretches of :func:`params`, streamed in batches of ``batch_miles``; the learner learns
    again every ``1 / updates`` of the train stretch's events, whatever the stretch's length (a
    fixed 1000 events, about a quick stretch's all, left its curve empty). The first model waits
    for 3 positive events, which the quick mile's simulated desert gives only after 0.75 miles
    (seed 1): its small batches still give a few points after that."""
    return {**params(quick), "batch_miles": 0.05 if quick else 0.5, "updates": 20}


def run_online(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = terrain.figures

    p = online_params(quick)
    _, _, train, test, _ = _prepared(quick, seed)
    update_every = max(1, -(-len(train) // p["updates"]))
    res = terrain.experiments.online_experiment(
        train,
        test,
        batch_miles=p["batch_miles"],
        seed=seed,
        update_every=update_every,
        progress=reporter("batches"),
    )
    ok = np.isfinite(res.auroc)
    notes = [
        f"the learner learns again after every {update_every} new events ({len(train)} in all); "
        "a batch before its first model is not scored (no point on the curve)"
    ]
    if ok.sum() < 2:
        notes.append(
            f"only {int(ok.sum())} of {len(res.miles)} batches were scored: too few for a curve "
            "(a longer train stretch or smaller batches give more)"
        )
    metrics = {
        "batches": len(res.miles),
        "batches_scored": int(ok.sum()),
        "final_auroc": float(res.auroc[ok][-1]) if ok.any() else None,
        "first_auroc": float(res.auroc[ok][0]) if ok.any() else None,
        "miles_to_first_model": float(res.miles[ok][0]) if ok.any() else None,
    }
    rows = [
        {"miles": float(m), "auroc": float(a), "tp_minus_5fp": float(t), "positives_seen": int(s)}
        for m, a, t, s in zip(res.miles, res.auroc, res.tp_minus_5fp, res.positives_seen)
    ]
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(figures.plot_online_learning(res), out, "online"),
                "Beyond the thesis (its sec. 3.9 proposal): learning "
                "while driving, the held-out score against miles driven.",
            )
        ],
        tables=[_table("online learning", rows)],
        data=_data(p, seed),
        notes=notes,
    )


register(
    Experiment(
        name="terrain.online",
        title="Online learning while driving (the thesis's next step)",
        thesis="sec. 3.9",
        thesis_data="proposed, not run",
        run=run_online,
        modules=MODULES + (f"{EXPERIMENTS}:online_experiment",),
        params=online_params,
    )
)
