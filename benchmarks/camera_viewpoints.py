"""Issue 23: choose the camera student on the training crops alone, then score it per test folder.

1. select -- every candidate of :data:`CANDIDATES` by ``shift_cv`` on train/ only (grouped 3-fold
             CV, held-out crops scored as they are and after the simulated camera change, camera
             seed 0), all at ``best``'s gamma x2 and C 3. The highest shifted-CV mean per-class
             accuracy wins (a candidate within 0.05 points of a cheaper one loses to it). The test
             folders are not read; the choice and the time it was made are written to the results.
2. test   -- the chosen candidate trained on all of train/ and scored on every GTI test folder, for
             each seed asked; it refuses to run before ``select`` has chosen, so nothing scored here
             can change the choice.

Usage: .venv/bin/python benchmarks/camera_viewpoints.py [--skip select|test] [--seeds 0,1]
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
from learn2drive.camera.experiments import PRESETS, data_folders, shift_cv, table_5_1
from learn2drive.io import shared_data_root

RESULTS = Path(__file__).parent / "results" / "camera_viewpoints.json"

#: Declared before any of them was scored (02:19 UTC, issue 23): the preset before issue 23 and the
#: same student with mirror-symmetric pooling (which makes the mirrored training crops copies, so it
#: trains on the originals).
CANDIDATES = {
    "A_pyramid_mirror": dataclasses.replace(PRESETS["best"], symmetric=False, mirror=True),
    "B_symmetric": dataclasses.replace(PRESETS["best"], symmetric=True, mirror=False),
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


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def choose(scores: dict[str, float]) -> str:
    """The selection rule: the highest shifted-CV score; within 0.05 points, the cheaper one."""
    top = max(scores.values())
    return next(n for n in CHEAPER_FIRST if n in scores and scores[n] >= top - 0.0005)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip", default="", help="comma-separated sections to skip: select,test")
    ap.add_argument("--seeds", default="0,1", help="seeds of the test section (default 0,1)")
    args = ap.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    train_dir, test_dir = data_folders(shared_data_root())
    results = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}

    def save():
        # test runs of other seeds may run at the same time: keep the entries they wrote
        fresh = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}
        results["test"] = {**fresh.get("test", {}), **results.get("test", {})}
        outputs.write_json(RESULTS, results)

    if "select" not in skip:
        sel = results.setdefault("select", {"candidates": {}})
        for name, cfg in CANDIDATES.items():
            if name in sel["candidates"]:
                continue
            if name in RECORDED:
                sel["candidates"][name] = {"label": cfg.label, **RECORDED[name]}
                continue
            t = time.perf_counter()
            r = shift_cv(train_dir, cfg, gamma_scales=(GAMMA_SCALE,), Cs=(C,), camera_seed=0)
            sel["candidates"][name] = {
                "label": cfg.label,
                "config": dataclasses.asdict(cfg),
                "clean_cv": r.clean[(GAMMA_SCALE, C)],
                "shifted_cv": r.shifted[(GAMMA_SCALE, C)],
                "wall_s": time.perf_counter() - t,
                "finished": _now(),
            }
            print(
                f"{name} ({cfg.label}): clean CV {100 * r.clean[(GAMMA_SCALE, C)]:.2f} %, "
                f"shifted CV {100 * r.shifted[(GAMMA_SCALE, C)]:.2f} %",
                flush=True,
            )
            save()
        scores = {n: c["shifted_cv"] for n, c in sel["candidates"].items()}
        if set(scores) == set(CANDIDATES) and "chosen" not in sel:
            sel["chosen"] = choose(scores)
            sel["chosen_at"] = _now()
            sel["rule"] = (
                "highest shifted-CV mean per-class accuracy on train/ only (grouped 3-fold CV, "
                "camera seed 0, gamma x2, C 3); within 0.05 points the cheaper candidate; the "
                "test folders were not read"
            )
            save()
        print(f"chosen on train/ only: {sel.get('chosen')} at {sel.get('chosen_at')}", flush=True)

    if "test" not in skip:
        chosen = results.get("select", {}).get("chosen")
        if chosen is None:
            print("no candidate chosen yet: run the select section first", file=sys.stderr)
            return 1
        for seed in [int(s) for s in args.seeds.split(",") if s.strip()]:
            cfg = dataclasses.replace(CANDIDATES[chosen], seed=seed)
            t = time.perf_counter()
            row = table_5_1(train_dir, test_dir, [cfg]).rows[0]
            s = row.score.as_dict()
            results.setdefault("test", {})[str(seed)] = {
                "chosen": chosen,
                "label": cfg.label,
                "scored": _now(),
                "chosen_at": results["select"]["chosen_at"],
                "n_train": row.n_train,
                "wall_s": time.perf_counter() - t,
                **s,
            }
            save()
            folders = ", ".join(f"{k} {100 * v['accuracy']:.2f}" for k, v in s["folders"].items())
            print(
                f"seed {seed} ({chosen}, chosen {results['select']['chosen_at']}): mean "
                f"{100 * s['mean']:.2f} %, car {100 * s['car']:.2f}, non-car "
                f"{100 * s['noncar']:.2f}; {folders}",
                flush=True,
            )
    print(f"-> {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
