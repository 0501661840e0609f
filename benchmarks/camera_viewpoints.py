"""Issue 23: choose the camera student on the training crops alone, then score it per test folder.

1. select -- every candidate of :data:`CANDIDATES` by ``shift_cv`` on train/ only (grouped 3-fold
             CV, held-out crops scored as they are and after the simulated camera change, camera
             seed 0), all at ``best``'s gamma x2 and C 3. The highest shifted-CV mean per-class
             accuracy wins (a candidate within 0.05 points of a cheaper one loses to it). The test
             folders are not read; the choice and the time it was made are written to the results.
2. test   -- the chosen candidate trained on all of train/ and scored on every GTI test folder, for
             each seed asked; it refuses to run before ``select`` has chosen, so nothing scored here
             can change the choice.

3. exact  -- ``map_vs_exact`` on the chosen candidate's vectors (seed 0, cached by the selection
             and the seed-0 test; 1,000 training vectors per class, as the report): the scalable
             classifiers against the exact kernel SVMs.

``--round cost`` (issue 23's cost targets) scores D, the round-2 choice with a mirror-closed
codebook and every crop described by the BLAS dense SIFT, against the round-2 choice C (its
recorded ``select_reframe`` scores), by the same score; results under ``select_cost`` /
``test_cost`` / ``exact_cost``.

``--round reframe`` runs the same sections for the second round (:data:`ROUNDS`): the framing
augmentation against the round-1 choice, selected on the mean of the shifted and the reframed CV
scores (held-out training crops through ``descriptors.reframe``, seed 1), results under
``select_reframe`` / ``test_reframe`` / ``exact_reframe``.

Usage: .venv/bin/python benchmarks/camera_viewpoints.py [--round symmetric|reframe|cost]
       [--skip select|test] [--seeds 0,1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from learn2drive import outputs
from learn2drive.camera.experiments import (
    PRESETS,
    data_folders,
    map_vs_exact,
    shift_cv,
    table_5_1,
)
from learn2drive.io import shared_data_root

RESULTS = Path(__file__).parent / "results" / "camera_viewpoints.json"

#: Declared before any of them was scored (02:19 UTC, issue 23): the preset before issue 23 and the
#: same student with mirror-symmetric pooling (which makes the mirrored training crops copies, so it
#: trains on the originals).
CANDIDATES = {
    "A_pyramid_mirror": dataclasses.replace(
        PRESETS["best"], symmetric=False, mirror=True, reframe=False
    ),
    "B_symmetric": dataclasses.replace(
        PRESETS["best"], symmetric=True, mirror=False, reframe=False
    ),
}
#: Candidates already scored by the same ``shift_cv`` call (same data, seeds and grid cell, so the
#: same numbers): A is the preset's own selection run (benchmarks/README.md, camera, "Descriptor
#: windows inside the crop": C1 at gamma x2, C 3), not run again for lack of CPU time.
RECORDED = {
    "A_pyramid_mirror": {
        "clean_cv": 0.9873,
        "shifted_cv": 0.9744,
        "source": "benchmarks/README.md, camera: helper-24 (18:31-19:03 UTC), C1 x2, to 2 decimals",
    }
}
#: Cost order for the tie rule (cheaper first): B trains the SVM on half the windows.
CHEAPER_FIRST = ("B_symmetric", "A_pyramid_mirror")
GAMMA_SCALE, C = 2.0, 3.0

#: Round 2, declared at 05:37 UTC before either candidate was scored (issue 23): the round-1 choice
#: and the same student with a :func:`~learn2drive.camera.descriptors.reframe` copy of every
#: training crop of both classes (tighter, off-centre, lower contrast; seeded by the student's
#: seed). Score: the mean of the shifted CV (camera change, seed 0) and the reframed CV (held-out
#: originals through ``reframe`` with seed 1, so no draw is one a training copy had); the highest
#: wins, within 0.05 points the cheaper (the round-1 choice: half the windows). The reframed proxy
#: is of the augmentation's own family, so it favours C by construction: the shifted score is
#: reported beside it.
REFRAME_CANDIDATES = {
    "B_symmetric": CANDIDATES["B_symmetric"],
    "C_symmetric_reframe": dataclasses.replace(CANDIDATES["B_symmetric"], reframe=True),
}
#: Round 3 (cost), declared at 08:57 UTC before D was scored (issue 23's training-time and encoding
#: targets): C, the round-2 choice, and D = C with a mirror-closed codebook (``mirror_codebook``:
#: 500 centres fitted on 150,000 drawn descriptors and their mirror images, plus those centres
#: mirrored, so the symmetric coder codes each descriptor once) and every crop's dense SIFT by the
#: BLAS ``transform_batched`` (``batched``; C described only its reframed copies so). Same score as
#: round 2; D, the cheaper, is chosen unless its score is more than 0.20 points below C's (the
#: price allowed for the cost targets, a sixth of C's 1.13-point margin over B).
COST_CANDIDATES = {
    "C_symmetric_reframe": REFRAME_CANDIDATES["C_symmetric_reframe"],
    "D_cost": dataclasses.replace(
        REFRAME_CANDIDATES["C_symmetric_reframe"], mirror_codebook=True, batched=True
    ),
}
ROUNDS = {
    "symmetric": {
        "candidates": CANDIDATES,
        "cheaper_first": CHEAPER_FIRST,
        "reframe_seed": None,
        "key": "",
    },
    "reframe": {
        "candidates": REFRAME_CANDIDATES,
        "cheaper_first": ("B_symmetric", "C_symmetric_reframe"),
        "reframe_seed": 1,
        "key": "_reframe",
    },
    "cost": {
        "candidates": COST_CANDIDATES,
        "cheaper_first": ("D_cost", "C_symmetric_reframe"),
        "reframe_seed": 1,
        "key": "_cost",
        "tolerance": 0.0020,
        # C's scores from round 2's selection: the same shift_cv call, data, seeds and grid cell
        "recorded": {"C_symmetric_reframe": "select_reframe"},
    },
}


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def choose(scores: dict[str, float], cheaper_first=CHEAPER_FIRST, tolerance=0.0005) -> str:
    """The selection rule: the highest score; within ``tolerance`` (0.05 points), the cheaper
    one."""
    top = max(scores.values())
    return next(n for n in cheaper_first if n in scores and scores[n] >= top - tolerance)


def selection_score(candidate: dict) -> float:
    """A candidate's score: its shifted CV, or with a reframed CV the mean of the two."""
    if "reframed_cv" in candidate:
        return (candidate["shifted_cv"] + candidate["reframed_cv"]) / 2
    return candidate["shifted_cv"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--skip", default="", help="comma-separated sections to skip: select,test,exact"
    )
    ap.add_argument("--seeds", default="0,1", help="seeds of the test section (default 0,1)")
    ap.add_argument(
        "--round",
        default="symmetric",
        choices=sorted(ROUNDS),
        help="which round (default symmetric)",
    )
    args = ap.parse_args(argv)
    rnd = ROUNDS[args.round]
    candidates, key, reframe_seed = rnd["candidates"], rnd["key"], rnd["reframe_seed"]
    sel_key, test_key = "select" + key, "test" + key
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    train_dir, test_dir = data_folders(shared_data_root())
    results = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}

    def save():
        # test runs of other seeds may run at the same time: keep the entries they wrote
        fresh = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}
        results[test_key] = {**fresh.get(test_key, {}), **results.get(test_key, {})}
        outputs.write_json(RESULTS, results)

    if "select" not in skip:
        sel = results.setdefault(sel_key, {"candidates": {}})
        for name, cfg in candidates.items():
            if name in sel["candidates"]:
                continue
            if name in RECORDED and reframe_seed is None:
                sel["candidates"][name] = {"label": cfg.label, **RECORDED[name]}
                continue
            if name in rnd.get("recorded", {}):
                source = rnd["recorded"][name]
                sel["candidates"][name] = {
                    **results[source]["candidates"][name],
                    "source": f"results {source} (the same shift_cv call)",
                }
                continue
            t = time.perf_counter()
            r = shift_cv(
                train_dir,
                cfg,
                gamma_scales=(GAMMA_SCALE,),
                Cs=(C,),
                camera_seed=0,
                reframe_seed=reframe_seed,
            )
            cell = (GAMMA_SCALE, C)
            sel["candidates"][name] = {
                "label": cfg.label,
                "config": dataclasses.asdict(cfg),
                "clean_cv": r.clean[cell],
                "shifted_cv": r.shifted[cell],
                **({} if r.reframed is None else {"reframed_cv": r.reframed[cell]}),
                "wall_s": time.perf_counter() - t,
                "finished": _now(),
            }
            sel["candidates"][name]["score"] = selection_score(sel["candidates"][name])
            reframed = "" if r.reframed is None else f", reframed CV {100 * r.reframed[cell]:.2f} %"
            print(
                f"{name} ({cfg.label}): clean CV {100 * r.clean[cell]:.2f} %, "
                f"shifted CV {100 * r.shifted[cell]:.2f} %{reframed}",
                flush=True,
            )
            save()
        scores = {n: selection_score(c) for n, c in sel["candidates"].items()}
        if set(scores) == set(candidates) and "chosen" not in sel:
            tolerance = rnd.get("tolerance", 0.0005)
            sel["chosen"] = choose(scores, rnd["cheaper_first"], tolerance)
            sel["chosen_at"] = _now()
            sel["rule"] = (
                "highest shifted-CV mean per-class accuracy on train/ only (grouped 3-fold CV, "
                "camera seed 0, gamma x2, C 3); within 0.05 points the cheaper candidate; the "
                "test folders were not read"
            ).replace("0.05 points", f"{100 * tolerance:.2f} points")
            if reframe_seed is not None:
                sel["rule"] = sel["rule"].replace(
                    "highest shifted-CV",
                    f"highest mean of the shifted-CV and reframed-CV (reframe seed {reframe_seed})",
                )
            save()
        print(f"chosen on train/ only: {sel.get('chosen')} at {sel.get('chosen_at')}", flush=True)

    if "test" not in skip:
        chosen = results.get(sel_key, {}).get("chosen")
        if chosen is None:
            print("no candidate chosen yet: run the select section first", file=sys.stderr)
            return 1
        for seed in [int(s) for s in args.seeds.split(",") if s.strip()]:
            cfg = dataclasses.replace(candidates[chosen], seed=seed)
            t = time.perf_counter()
            row = table_5_1(train_dir, test_dir, [cfg]).rows[0]
            s = row.score.as_dict()
            results.setdefault(test_key, {})[str(seed)] = {
                "chosen": chosen,
                "label": cfg.label,
                "scored": _now(),
                "chosen_at": results[sel_key]["chosen_at"],
                "n_train": row.n_train,
                "wall_s": time.perf_counter() - t,
                **s,
            }
            save()
            folders = ", ".join(f"{k} {100 * v['accuracy']:.2f}" for k, v in s["folders"].items())
            print(
                f"seed {seed} ({chosen}, chosen {results[sel_key]['chosen_at']}): mean "
                f"{100 * s['mean']:.2f} %, car {100 * s['car']:.2f}, non-car "
                f"{100 * s['noncar']:.2f}; {folders}",
                flush=True,
            )
    if "exact" not in skip and results.get(sel_key, {}).get("chosen"):
        chosen = results[sel_key]["chosen"]
        cfg = dataclasses.replace(candidates[chosen], seed=0)
        names = ("cubic", "cubic_libsvm", "hik_map", "hik_exact")
        runs = dict(zip(names, map_vs_exact(train_dir, test_dir, cfg, names=names)))
        r = {n: {"mean": run.score.mean, "fit_s": run.fit_s} for n, run in runs.items()}
        r["cubic_minus_libsvm_points"] = 100 * (
            runs["cubic"].score.mean - runs["cubic_libsvm"].score.mean
        )
        r["map_minus_exact_points"] = 100 * (
            runs["hik_map"].score.mean - runs["hik_exact"].score.mean
        )
        results["exact" + key] = {"chosen": chosen, "seed": 0, "scored": _now(), **r}
        save()
        print(
            f"map vs exact ({chosen}, seed 0): cubic {100 * r['cubic']['mean']:.2f} % vs libsvm "
            f"{100 * r['cubic_libsvm']['mean']:.2f} %; intersection map "
            f"{100 * r['hik_map']['mean']:.2f} % vs exact {100 * r['hik_exact']['mean']:.2f} %",
            flush=True,
        )
    print(f"-> {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
