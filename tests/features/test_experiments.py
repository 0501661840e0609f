"""The chapter-4 results: the results.json layout they write, read back the same by ``verdict``."""

import json

import numpy as np
import pytest

from learn2drive.features.evaluation import Comparison, Curves, TaskData
from learn2drive.features.experiments import (
    Chapter4Result,
    ComparisonResult,
    ExperimentConfig,
    RotationCurve,
    RotationResult,
    compare_parameters,
    verdict,
)

LABELS = ("optimised on driving (own)", "optimised on endoscopy (other)", "library defaults")


def _comparison() -> Comparison:
    rng = np.random.default_rng(0)
    comp = Comparison("cars", "hog")
    for label, level in zip(LABELS, (0.8, 0.7, 0.6)):
        comp.curves[label] = Curves(
            label,
            "hog",
            {"cell_size": 8},
            [1, 2],
            level + 0.01 * rng.random((2, 3)),
            [5, 10],
            level - 0.05 + 0.01 * rng.random((2, 3)),
            2,
        )
    return comp


def test_a_comparison_keeps_the_results_json_layout_and_reads_back_equal():
    comp = _comparison()
    result = ComparisonResult.of(comp)
    as_before = {
        "task": comp.task,
        "feature": comp.feature,
        "table": comp.table(),
        "curves": [c.to_dict() for c in comp.curves.values()],
    }
    written = result.to_dict()
    assert written == as_before
    assert [list(c) for c in written["curves"]] == [list(c) for c in as_before["curves"]]
    assert ComparisonResult.from_dict(json.loads(json.dumps(written))) == result


def test_the_verdict_reads_the_table_and_the_whole_curves():
    lines = verdict([ComparisonResult.of(_comparison())])
    assert len(lines) == 4  # (other-domain, defaults) x (finest grid, whole curves)
    assert all(line.startswith("cars/hog (") and " beats " in line for line in lines)
    assert "grid 2" in lines[0] and "whole curves" in lines[1]


def test_rotation_reads_back_equal_and_without_what_the_figure_does_not_need():
    rot = RotationResult(
        [0, 10], {"defaults": RotationCurve(True, [0.0, 0.1], [0.0, 0.01], 36)}, ["a.jpg"], (1, 2)
    )
    written = json.loads(json.dumps(rot.to_dict()))
    assert list(written) == ["frames", "centre", "angles_deg", "curves"]
    assert list(written["curves"]["defaults"]) == ["rotation_invariant", "ori_bins", "mean", "std"]
    assert RotationResult.from_dict(written) == RotationResult(
        [0, 10], {"defaults": RotationCurve(True, [0.0, 0.1], [0.0, 0.01], 36)}, ["a.jpg"], (1, 2)
    )
    bare = RotationResult.from_dict(
        {
            "angles_deg": [0],
            "curves": {"x": {**written["curves"]["defaults"], "mean": [0], "std": [0]}},
        }
    )
    assert bare.frames == [] and bare.centre is None and bare.curves["x"].ori_bins == 36


def test_the_whole_result_leaves_out_what_was_not_run():
    cfg = ExperimentConfig(data_root="d", cache_dir="c", features=("hog",))
    comps = [ComparisonResult.of(_comparison())]
    result = Chapter4Result(cfg, {}, {}, {}, {}, comps, verdict(comps))
    written = result.to_dict()
    assert list(written) == [
        "config",
        "patch_sets",
        "endoscopy_split",
        "sfm",
        "searches",
        "comparisons",
        "verdict",
        "declared_before_scoring",
        "claims",
    ]
    assert written["config"]["tracker"]["max_corners"] == cfg.tracker.max_corners
    assert result.comparison("cars", "hog") is comps[0]


def _noisy_task(n_per_class=16, n_trials=2, seed=0) -> TaskData:
    """Two classes of 64x64 images, vertical vs diagonal stripes under heavy noise: hard enough
    that the five parameter choices differ."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:64, :64]
    pattern = {0: np.sin(x / 3.0), 1: np.sin((x + y) / 3.0)}
    images, labels = [], []
    for c in (0, 1):
        for _ in range(2 * n_per_class):
            img = 128 + 20 * pattern[c] + 60 * rng.standard_normal((64, 64))
            images.append(np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, 2))
            labels.append(c)
    images, labels = np.stack(images), np.array(labels)
    trials = []
    for _ in range(n_trials):
        perm = [rng.permutation(np.flatnonzero(labels == c)) for c in (0, 1)]
        tr = np.concatenate([p[: n_per_class // 2] for p in perm])
        te = np.concatenate([p[n_per_class // 2 :] for p in perm])
        trials.append((tr, te))
    return TaskData("noisy", images, labels, trials, n_per_class // 2, 2)


def test_the_comparison_gives_the_numbers_of_the_experiment_before_it_was_split_into_stages():
    """Recorded with ``learn2drive.features.experiment.run``'s loop before it became
    :func:`compare_parameters` (the same seed gives the same table and verdict)."""
    cfg = ExperimentConfig(
        data_root="unused",
        cache_dir="unused",
        features=("hog",),
        grids=(1, 2),
        best_search_trials=1,
        best_search_grid=1,
        n_jobs=1,
    )
    optimised = {
        ("hog", "driving"): {"l2_threshold": 0.1},
        ("hog", "endoscopy"): {"cell_size": 4, "block_size": 8, "block_stride": 4, "win_size": 16},
    }
    (result,) = compare_parameters(cfg, [(_noisy_task(), "driving", "endoscopy")], optimised)
    recorded = {
        "optimised on driving (own)": (0.5833333333333334, 0.0625),
        "optimised on endoscopy (other)": (0.5416666666666667, 0.020833333333333315),
        "library defaults": (0.5833333333333334, 0.0625),
        "approx. best (test set)": (0.6458333333333334, 0.0625),
        "approx. worst (test set)": (0.42708333333333337, 0.010416666666666657),
    }
    assert [r["params"] for r in result.table] == list(recorded)
    measured = [v for r in result.table for v in (r["accuracy_mean"], r["accuracy_std"])]
    assert measured == pytest.approx([v for pair in recorded.values() for v in pair], abs=1e-12)
    assert verdict([result]) == [
        "noisy/hog (grid 2): own-domain 0.583±0.062 beats other-domain 0.542±0.021 "
        "(difference +0.042, within one std)",
        "noisy/hog (whole curves): own-domain 0.562±0.054 beats other-domain 0.529±0.037 "
        "(difference +0.033, within one std)",
        "noisy/hog (grid 2): own-domain 0.583±0.062 ties defaults 0.583±0.062 "
        "(difference +0.000, within one std)",
        "noisy/hog (whole curves): own-domain 0.562±0.054 ties defaults 0.562±0.054 "
        "(difference +0.000, within one std)",
    ]
