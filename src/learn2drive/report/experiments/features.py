"""Chapter 4 (feature optimization from video) through
:func:`learn2drive.features.experiments.chapter4`.

One run of the part's experiment (patch sets from both videos, the searches, both tasks, rotation)
feeds every figure of the chapter; it is memoised per (data, quick, seed, cache), so the figures of
one reproduce share it. Patch sets are cached where the part caches them
(:func:`learn2drive.cache.cache_dir` ``("features")``), so a second run skips the tracking.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from learn2drive import features
from learn2drive.progress import reporter
from learn2drive.report import thesis
from learn2drive.report.experiments.common import save
from learn2drive.report.registry import Experiment, Outcome, Reference, Table, register

MODULES = ("learn2drive.features.experiments:chapter4", "learn2drive.features.figures")
NEEDS = ("video/driving", "video/endoscopy/seq1", "images/vehicles", "video/opencv")
DOMAIN = {"driving": "cars", "endoscopy": "surgical"}  # our domains, the thesis's names
THESIS_DATA = "Street View driving video (cars task) and sinus endoscopy video (surgical task)"


def params(quick: bool) -> dict:
    """Changes to the part's :class:`~learn2drive.features.experiments.ExperimentConfig` defaults:
    the full setting keeps the thesis's 100 examples per class and 10 trials per point, with one
    search pass (of the default two) and 2 trials for the test-set best / worst search, to stay
    within the hour on 2 cores; quick is smaller still."""
    if quick:
        return {
            "objective_sets": 100,
            "passes": 1,
            "n_trials": 3,
            "cars_pool_per_class": 100,
            "grids": [1, 2, 4],
            "best_search_trials": 2,
        }
    return {"passes": 1, "n_trials": 10, "best_search_trials": 2}


@functools.lru_cache(maxsize=2)
def _result(data: str, quick: bool, seed: int):
    """The part's whole experiment; patch sets come from (and go to) the part's own cache folder."""

    p = params(quick)
    if "grids" in p:
        p = {**p, "grids": tuple(p["grids"])}
    cfg = features.experiments.ExperimentConfig(data_root=data, seed=seed, **p)
    return features.experiments.chapter4(cfg, progress=reporter("frames"))


def _get(data, out: Path, seed: int, quick: bool):
    return _result(str(data), quick, seed)


def _used(data) -> list[str]:
    return [str(Path(data) / n) for n in NEEDS]


def _comparison(task: str, feature: str):
    def run(data, out: Path, seed: int, quick: bool) -> Outcome:
        figures, experiments = features.figures, features.experiments

        result = _get(data, out, seed, quick)
        comp = result.comparison(task, feature)
        rows = comp.table
        metrics = {f"{r['params']}: accuracy": r["accuracy_mean"] for r in rows}
        metrics.update({f"{r['params']}: std": r["accuracy_std"] for r in rows})
        if task == "correspondence":
            metrics["correspondence_chance"] = 1 / 20
        else:
            metrics["cars_chance"] = 0.5
        metrics["trials"] = result.config.n_trials
        claim = next(
            (r for r in result.claims if (r["task"], r["feature"]) == (task, feature)), None
        )
        if claim is not None:
            metrics["claim"] = " / ".join(
                f"{claim[k + '_mean']:.3f}±{claim[k + '_std']:.3f}"
                for k in ("own", "other", "defaults")
            ) + (": holds" if claim["holds"] else ": does not hold")
        cols = list(rows[0]) if rows else []
        verdict = experiments.claim_sentences([claim] if claim else [])
        verdict.append(
            "Evaluation settings fixed before any test accuracy was computed: "
            + json.dumps(result.declared)
        )
        verdict += [v for v in result.verdict if v.startswith(f"{task}/{feature} (")]
        return Outcome(
            metrics=metrics,
            figures=[
                (
                    save(figures.plot_accuracy_curves(comp), out, f"{task}_{feature}"),
                    f"{feature.upper()} on the {task} task: "
                    "accuracy vs descriptors per image and vs "
                    "training examples per class, for own-domain, "
                    "other-domain, library-default and "
                    "test-set best / worst parameters (mean and std over trials).",
                )
            ],
            tables=[Table(f"{task} / {feature}", cols, [[r[c] for c in cols] for r in rows])],
            data=_used(data),
            notes=verdict,
        )

    return run


def _claim_reference(task: str, fig: str) -> Reference:
    """The figure's claim as a README row: ours is own / other / defaults (mean±std) and the
    verdict (:func:`learn2drive.features.experiments.claims`)."""
    beats = "other domain's and defaults" if task == "cars" else "other domain's"
    return Reference(
        "own / other / defaults accuracy, mean±std; own beats " + beats + " beyond std?",
        f"own beats {beats}",
        "",
        f"Fig. {fig.replace('_', '.')}",
    )


for _task, _feature, _fig in (
    ("cars", "hog", "4_4"),
    ("correspondence", "hog", "4_5"),
    ("cars", "sift", "4_7"),
    ("correspondence", "sift", "4_8"),
):
    register(
        Experiment(
            name=f"features.fig{_fig}_{_feature}_{'cars' if _task == 'cars' else 'surgical'}",
            title=f"{_feature.upper()} optimised per domain: the "
            f"{'cars' if _task == 'cars' else 'surgical'} task",
            thesis=f"Fig. {_fig.replace('_', '.')}",
            thesis_data=THESIS_DATA,
            run=_comparison(_task, _feature),
            modules=MODULES,
            needs=NEEDS,
            references={
                "claim": _claim_reference(_task, _fig),
                **{
                    k: thesis.FEATURES_TASKS[k]
                    for k in (("cars_chance",) if _task == "cars" else ("correspondence_chance",))
                    + ("trials",)
                },
            },
            params=params,
        )
    )


def run_rotation(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = features.figures

    result = _get(data, out, seed, quick)
    rot = result.rotation
    metrics = {"trials": len(rot.frames), "step_deg": rot.angles_deg[1] - rot.angles_deg[0]}
    for label, c in rot.curves.items():
        metrics[f"{label}: change at 90 deg"] = c.mean[rot.angles_deg.index(90)]
        metrics[f"{label}: rotation invariant"] = c.rotation_invariant
    tables = []
    if result.graffiti is not None:
        g = result.graffiti
        if isinstance(g, dict) and g and all(isinstance(v, dict) for v in g.values()):
            cols = sorted({k for v in g.values() for k in v})
            tables.append(
                Table(
                    "graffiti pair (ground-truth homography) matching",
                    ["parameters", *cols],
                    [[label, *[v.get(c) for c in cols]] for label, v in g.items()],
                )
            )
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(figures.plot_descriptor_change_vs_rotation(rot), out, "rotation"),
                "Fig. 4.9 counterpart: SIFT descriptor change (eq. 4.3) vs rotation about the "
                "endoscope circle's centre; optimised parameters lose rotation invariance.",
            )
        ],
        tables=tables,
        data=_used(data),
    )


register(
    Experiment(
        name="features.fig4_9_rotation",
        title="SIFT rotation invariance switched off by the optimisation",
        thesis="Fig. 4.9",
        thesis_data="every 50th frame of the surgical video, rotated",
        run=run_rotation,
        modules=MODULES,
        needs=NEEDS,
        references=thesis.FEATURES_ROTATION,
        params=params,
    )
)


def run_hog_table(data, out: Path, seed: int, quick: bool) -> Outcome:
    result = _get(data, out, seed, quick)
    metrics, rows = {}, []
    keys = list(thesis.HOG_TABLE["cars"])
    for domain, name in DOMAIN.items():
        best = result.searches[f"hog/{domain}"]["best"]
        for k in keys:
            if isinstance(best.get(k), (int, float)) and not isinstance(best.get(k), bool):
                metrics[f"{name}_{k}"] = best[k]
        rows.append([name, "thesis", *[thesis.HOG_TABLE[name][k] for k in keys]])
        rows.append([name, "learn2drive", *[best.get(k) for k in keys]])
    return Outcome(
        metrics=metrics,
        tables=[
            Table(
                "Table 4.1 beside ours (learned HOG parameters)",
                ["data set", "source", *keys],
                rows,
            )
        ],
        data=_used(data)[:2],
        notes=[
            "our 'cars' domain is the driving videos "
            "(solidWhiteRight, test_video), 'surgical' the endoscopy video; HOG geometries are "
            "held at the thesis's length 36 (sec. 4.6.2)"
        ],
    )


register(
    Experiment(
        name="features.table4_1_hog",
        title="Learned HOG parameters per domain",
        thesis="Table 4.1",
        thesis_data=THESIS_DATA,
        run=run_hog_table,
        modules=MODULES,
        needs=NEEDS,
        references=thesis.FEATURES_HOG,
        params=params,
    )
)
