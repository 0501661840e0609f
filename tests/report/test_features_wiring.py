"""The report's chapter-4 experiments read the part's typed result (:class:`Chapter4Result`)."""

from pathlib import Path

from learn2drive.features.experiments import (
    AccuracyCurves,
    Chapter4Result,
    ComparisonResult,
    ExperimentConfig,
    RotationCurve,
    RotationResult,
    claims,
    declared_settings,
    verdict,
)
from learn2drive.report.experiments import features as wiring

LABELS = ("optimised on driving (own)", "optimised on endoscopy (other)", "library defaults")


def _comparison(task: str) -> ComparisonResult:
    curves = [
        AccuracyCurves(label, [1, 2], [a, a], [0.01, 0.01], [5, 10], 2, [a, a], [0.0, 0.0])
        for label, a in zip(LABELS, (0.9, 0.8, 0.7))
    ]
    table = [
        {
            "task": task,
            "feature": "hog",
            "params": c.label,
            "grid": 2,
            "accuracy_mean": c.acc_vs_grid_mean[-1],
            "accuracy_std": 0.01,
        }
        for c in curves
    ]
    return ComparisonResult(task, "hog", table, curves)


def _result() -> Chapter4Result:
    comps = [_comparison("cars"), _comparison("correspondence")]
    hog = {"win_size": 16, "cell_size": 4, "gamma_correction": True}
    cfg = ExperimentConfig(data_root="d", cache_dir="c", n_trials=3)
    return Chapter4Result(
        config=cfg,
        patch_sets={},
        endoscopy_split={},
        sfm={},
        searches={"hog/driving": {"best": hog}, "hog/endoscopy": {"best": hog}},
        comparisons=comps,
        verdict=verdict(comps),
        rotation=RotationResult(
            list(range(0, 181, 10)),
            {"defaults": RotationCurve(True, [0.1] * 19, [0.0] * 19)},
            ["a.jpg", "b.jpg"],
        ),
        graffiti={"opencv": {"matches": 10, "correct": 8, "precision": 0.8}},
        declared=declared_settings(cfg),
        claims=claims(comps),
    )


def test_the_report_reads_tables_figures_rotation_and_the_hog_parameters(monkeypatch, tmp_path):
    monkeypatch.setattr(wiring, "_get", lambda data, out, seed, quick: _result())
    data = Path("data")
    cars = wiring._comparison("cars", "hog")(data, tmp_path, 0, True)
    assert cars.metrics["optimised on driving (own): accuracy"] == 0.9
    assert cars.metrics["trials"] == 3 and cars.metrics["cars_chance"] == 0.5
    assert cars.metrics["claim"] == "0.900±0.010 / 0.800±0.010 / 0.700±0.010: holds"
    assert (
        cars.notes[0].startswith("Fig. 4.4 (HOG, cars): own 0.900±0.010")
        and "HOLDS" in cars.notes[0]
    )
    assert cars.notes[1].startswith("Evaluation settings fixed before any test accuracy")
    assert len(cars.notes) == 6 and all(n.startswith("cars/hog (") for n in cars.notes[2:])
    assert (tmp_path / cars.figures[0][0]).stat().st_size > 1000
    rot = wiring.run_rotation(data, tmp_path, 0, True)
    assert rot.metrics["trials"] == 2 and rot.metrics["step_deg"] == 10
    assert rot.metrics["defaults: change at 90 deg"] == 0.1
    assert rot.tables[0].rows == [["opencv", 8, 10, 0.8]]
    hog = wiring.run_hog_table(data, tmp_path, 0, True)
    assert hog.metrics["cars_win_size"] == 16 and hog.metrics["surgical_cell_size"] == 4
