"""Why eq. 4.2 does or does not pick parameters that do well on the tasks (issue #21): each
candidate cause measured with a number. docs/features_claim.md reads these numbers.

All cars-task numbers here use the *same-source* split (disjoint KITTI / Extras crops from train/),
never the GTI test crops, so the choices made from these measurements do not look at the test set.

1. objective vs descriptor length and contrast: eq. 4.2 (raw and scale-invariant) over HOG settings
   beside each setting's descriptor length, mean descriptor element and same-source cars accuracy;
   Spearman correlations (a good objective correlates *negatively* with accuracy);
2. appearance held by the patch sets: nearest-neighbour distance (default HOG) from car-crop windows
   to driving patches, against that from driving patches of other sets and from endoscopy patches;
3. patch sets: count, views, frame spans, within-set pixel change, per domain;
4. the search: per-pass best, and whether the best value of a grid lies at its bound;
5. pooling of the cars task: accuracy vs grid and the fraction of the crop the windows cover.

Usage: PYTHONPATH=src .venv/bin/python benchmarks/features_claim.py [--settings 60] [--sift 24]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from learn2drive import outputs
from learn2drive.features import experiments as E
from learn2drive.features.evaluation import accuracy_trials, cars_task, grid_points
from learn2drive.features.objective import ObjectiveData, describe, objective_value
from learn2drive.features.search import SPACES, search
from learn2drive.io import shared_data_root

ROOT = Path(__file__).resolve().parent


def _rho(a, b) -> float | None:
    """Spearman's rank correlation; None where one side is constant (e.g. SIFT's length)."""
    if len(set(a)) < 2 or len(set(b)) < 2:
        return None
    return float(spearmanr(a, b).statistic)


def objective_parts(feature: str, params: dict, data: ObjectiveData) -> dict:
    """Eq. 4.2 (raw, scale-invariant), its within / between means, and the descriptor's size."""
    n, k = data.patches.shape[:2]
    d = describe(feature, data.patches.reshape(n * k, *data.patches.shape[2:]), params)
    d = d.reshape(n, k, -1)
    raw = objective_value(d, data.other, data.gamma)
    within = np.mean([np.abs(x[:, None] - x[None]).mean() for x in d])
    between = np.mean([np.abs(x[:, None] - d[o][None]).mean() for x, o in zip(d, data.other)])
    return {
        "objective": raw,
        "objective_scale_invariant": objective_value(d, data.other, data.gamma, True),
        "within": float(within),
        "between": float(between),
        "length": int(d.shape[-1]),
        "mean_element": float(np.abs(d).mean()),
    }


def sample_settings(feature: str, n: int, rng) -> list[dict]:
    """``n`` random settings from the feature's search space (joint keys drawn jointly)."""
    out = []
    for _ in range(n):
        s = {}
        for key, values in SPACES[feature].items():
            v = values[rng.integers(len(values))]
            s.update(zip(key, v) if isinstance(key, tuple) else {key: v})
        out.append(s)
    return out


def objective_vs_task(feature, settings, data, task, grid) -> dict:
    """Each setting's objective parts and same-source cars accuracy, and their rank correlations."""
    rows = []
    for s in settings:
        row = {"params": s, **objective_parts(feature, s, data)}
        row["cars_accuracy"] = float(accuracy_trials(task, feature, s, grid).mean())
        rows.append(row)
    acc = [r["cars_accuracy"] for r in rows]
    corr = {
        "rho(objective, cars_accuracy)": _rho([r["objective"] for r in rows], acc),
        "rho(objective_scale_invariant, cars_accuracy)": _rho(
            [r["objective_scale_invariant"] for r in rows], acc
        ),
        "rho(objective, length)": _rho([r["objective"] for r in rows], [r["length"] for r in rows]),
        "rho(objective, mean_element)": _rho(
            [r["objective"] for r in rows], [r["mean_element"] for r in rows]
        ),
        "rho(length, cars_accuracy)": _rho([r["length"] for r in rows], acc),
    }
    lengths = np.array([r["length"] for r in rows])
    common = np.bincount(lengths).argmax() if len(set(lengths)) > 1 else lengths[0]
    same = [r for r in rows if r["length"] == common]
    if len(same) >= 5:
        corr[f"rho(objective, cars_accuracy) at length {common} ({len(same)} settings)"] = _rho(
            [r["objective"] for r in same], [r["cars_accuracy"] for r in same]
        )
    best = min(rows, key=lambda r: r["objective"])
    corr["cars_accuracy of the objective's best sampled setting"] = best["cars_accuracy"]
    corr["cars_accuracy best / median / worst sampled"] = [
        float(np.max(acc)),
        float(np.median(acc)),
        float(np.min(acc)),
    ]
    return {"correlations": corr, "rows": rows}


def appearance(sets: dict, task, rng, n: int = 1500) -> dict:
    """Median nearest-neighbour L1 distance (default HOG, 32x32 windows) of car-crop windows,
    resized to the patch size, to the driving patches; beside it the same for driving patches of
    held-out sets and for endoscopy patches (a larger ratio: the crops look less like the video)."""
    size = sets["driving"].patches.shape[1]
    import cv2

    crops = task.images[task.labels == 1]
    crop_wins = np.stack([cv2.resize(c, (size, size), interpolation=cv2.INTER_AREA) for c in crops])
    drv = sets["driving"]
    ids = np.unique(drv.set_ids)
    held = rng.choice(ids, len(ids) // 5, replace=False)
    in_held = np.isin(drv.set_ids, held)
    ref_idx = rng.choice(np.flatnonzero(~in_held), min(n * 4, int((~in_held).sum())), False)
    ref = describe("hog", drv.patches[ref_idx], {})

    def nn(p):
        d = describe("hog", p, {})
        return float(np.median([np.abs(ref - x).mean(1).min() for x in d]))

    pick = lambda a, m: a[rng.choice(len(a), min(m, len(a)), replace=False)]  # noqa: E731
    held_nn = nn(pick(drv.patches[in_held], n))
    out = {
        "driving held-out sets": held_nn,
        "car crops (resized to patch size)": nn(pick(crop_wins, n)),
        "car crops (centre 32x32 window)": nn(pick(crops[:, 16:48, 16:48], n)),
        "endoscopy patches": nn(pick(sets["endoscopy"].patches, n)),
    }
    return {"median_nn_distance": out, "ratio_to_driving": {k: v / held_nn for k, v in out.items()}}


def set_stats(ps) -> dict:
    """Count, views, frame span and within-set pixel change (first vs last view) of patch sets."""
    members = ps.set_members()
    views = np.array([len(m) for m in members])
    span = np.array([int(ps.frame_ids[m].max() - ps.frame_ids[m].min()) for m in members])
    long = [m for m in members if len(m) >= 10]
    change = [
        float(np.abs(ps.patches[m[0]].astype(float) - ps.patches[m[-1]].astype(float)).mean())
        for m in long
    ]
    return {
        "frames": int(len(np.unique(ps.frame_ids))),
        "sets": int(len(members)),
        "sets_with_10_views": int(len(long)),
        "sets_with_20_views": int((views >= 20).sum()),
        "median_views": float(np.median(views)),
        "median_frame_span": float(np.median(span)),
        "first_vs_last_view_mean_abs_pixel_change": float(np.median(change)) if change else None,
    }


def search_bounds(feature: str, data, passes: int = 2) -> dict:
    """Per-pass best and whether the best value of each 1-D grid is at an end of the grid."""
    per_pass = []
    best = None
    for p in range(passes):
        r = search(feature, data, passes=1, start=best, n_jobs=2)
        best = r.best
        per_pass.append({"pass": p + 1, "best": r.best, "score": r.best_score})
    at_bound = {}
    for key, values in SPACES[feature].items():
        if isinstance(key, tuple) or len(values) < 3:
            continue
        v = best[key]
        at_bound[key] = bool(v in (values[0], values[-1]))
    return {"per_pass": per_pass, "best_at_grid_bound": at_bound}


def pooling(task, settings: dict, grids=(1, 2, 4, 6)) -> dict:
    """Same-source cars accuracy per grid and the fraction of the 64x64 crop the windows cover."""
    out = {}
    for label, s in settings.items():
        win = s.get("win_size", 32)
        row = {}
        for g in grids:
            cover = np.zeros((64, 64), bool)
            for x, y in grid_points(64, g):
                x0, y0 = int(round(x)) - win // 2, int(round(y)) - win // 2
                cover[max(0, y0) : y0 + win, max(0, x0) : x0 + win] = True
            row[f"grid {g}"] = {
                "accuracy": float(accuracy_trials(task, "hog", s, g).mean()),
                "covered": float(cover.mean()),
            }
        out[label] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", type=int, default=60, help="random HOG settings scored")
    ap.add_argument("--sift", type=int, default=24, help="random SIFT settings scored")
    ap.add_argument("--grid", type=int, default=2, help="cars-task grid for the correlations")
    ap.add_argument("--trials", type=int, default=3, help="cars-task trials per setting")
    ap.add_argument("--seed", type=int, default=0, help="seed of every draw")
    ap.add_argument("--driving", choices=("clip", "all"), default="all", help="driving frames")
    ap.add_argument("--skip-search", action="store_true", help="skip the 2-pass HOG search")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    cfg = E.ExperimentConfig(data_root=str(shared_data_root()))
    if args.driving == "clip":
        cfg = replace(cfg, driving_sources=cfg.driving_sources[:1])
    sets = E.domain_patch_sets(cfg)
    task = cars_task(
        cfg.paths()["vehicles"], n_trials=args.trials, test_from="train", seed=args.seed
    )
    data = {
        d: ObjectiveData.sample(s, n_sets=cfg.objective_sets, seed=args.seed)
        for d, s in sets.items()
    }
    result = {"driving_sources": [str(s) for s in cfg.driving_sources], "grid": args.grid}
    result["patch_sets"] = {d: set_stats(s) for d, s in sets.items()}
    print("patch sets:", json.dumps(result["patch_sets"], indent=1))
    hog_settings = [{}] + sample_settings("hog", args.settings, rng)
    hog_settings += [
        {"win_size": 32, "block_size": 32, "block_stride": 10, "cell_size": 16, "sigma": None}
    ]
    result["hog"] = objective_vs_task("hog", hog_settings, data["driving"], task, args.grid)
    print("hog:", json.dumps(result["hog"]["correlations"], indent=1))
    sift_settings = [{}] + sample_settings("sift", args.sift, rng)
    result["sift"] = objective_vs_task("sift", sift_settings, data["driving"], task, args.grid)
    print("sift:", json.dumps(result["sift"]["correlations"], indent=1))
    result["appearance"] = appearance(sets, task, rng)
    print("appearance:", json.dumps(result["appearance"], indent=1))
    result["pooling"] = pooling(
        task,
        {
            "defaults (32/16/8/8)": {},
            "learned before #21 (12/6/6/6)": {
                "win_size": 12,
                "block_size": 6,
                "block_stride": 6,
                "cell_size": 6,
            },
            "table 4.1 cars (32/32/10/16)": {
                "win_size": 32,
                "block_size": 32,
                "block_stride": 10,
                "cell_size": 16,
            },
        },
    )
    print("pooling:", json.dumps(result["pooling"], indent=1))
    if not args.skip_search:
        result["search"] = {"hog/driving": search_bounds("hog", data["driving"])}
        print("search:", json.dumps(result["search"], indent=1))
    result["seconds"] = time.time() - t0
    out = ROOT / "results" / "features_claim.json"
    outputs.write_json(out, result)
    print(f"written {out} in {result['seconds']:.0f} s")


if __name__ == "__main__":
    main()
