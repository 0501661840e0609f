"""Why ``learn --update`` did not gain (issue 19): the update chain varied one thing at a time.

The drives of ``learn_sim.py updates`` (five quarter miles of the hard desert, seeds 102-106,
held-out half a mile of the desert, seed 101) simulated with ``--lasers`` roof lasers and the
``--human`` driver, written as MCAP and prepared as ``learn`` prepares a log; then learned one after
the other by each scheme, every model scored on the whole held-out drive (AUROC; the planner by its
loss on the held-out drive's human):

- ``bundle-1``: format 1's update (``--holdout`` of every log held out for good: the terrain
  classifier warm-started on the first part of every log, the planner refit on the first half of
  every trace);
- ``bundle``: the terrain and speed learners' own ``learn_prepared`` / ``update_prepared`` (what
  ``learn`` / ``learn --update`` run now: the earlier logs' tails folded in at each update);
- ``online``: the terrain part's online learner alone on all of each drive (docs/presets.md's
  experiment: one warm-started refit per drive on every event seen);
- ``scratch``: a search from scratch on all events of drives 1..k (no warm start).

Usage::

    .venv/bin/python benchmarks/learn_update_isolate.py --lasers 2 --human calibrated

Appends its rows to benchmarks/results/learn_update_isolate.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from learn_sim import RESULTS, held_out, planner_loss, sim_log  # noqa: E402

from learn2drive import outputs  # noqa: E402
from learn2drive.tables import format_table  # noqa: E402


def prepared(log: Path, work: Path, holdout: float):
    """The log's speed and terrain parts as ``learn`` prepares them (cached beside the log)."""
    from learn2drive.perception.logs import LOG_CODEC, read_log_task, unpack

    cache = work / f"{log.stem}.prepared.npz"
    if not cache.exists():
        LOG_CODEC.write(read_log_task(log, parts={"speed": {}, "terrain": {}}), cache)
    head, prep = unpack(LOG_CODEC.read(cache))
    return prep


def main(argv=None) -> int:
    from sklearn.metrics import roc_auc_score

    from learn2drive.perception.speed import SpeedLearner
    from learn2drive.perception.terrain import TerrainLearner
    from learn2drive.terrain import OnlineRoughnessLearner, RoughnessClassifier, TerrainDataset
    from learn2drive.terrain.dataset import ARRAY_FIELDS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/learn-sim"), help="drives cached here")
    ap.add_argument("--lasers", type=int, default=2, help="roof lasers at 1 degree")
    ap.add_argument("--human", default="calibrated", help="the simulated human")
    ap.add_argument("--miles", type=float, default=0.25, help="miles of each drive learned")
    ap.add_argument("--seeds", type=int, nargs="+", default=[102, 103, 104, 105, 106])
    ap.add_argument("--test-seed", type=int, default=101, help="the held-out drive's seed")
    ap.add_argument("--holdout", type=float, default=0.3, help="bundle: each log's tail held out")
    ap.add_argument(
        "--schemes",
        nargs="+",
        default=["bundle-1", "bundle", "online", "scratch"],
        help="what to run",
    )
    args = ap.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    kind = {"lasers": args.lasers, "human": args.human}
    test_log = sim_log(args.work, 0.5, args.test_seed, **kind)
    logs = [sim_log(args.work, args.miles, s, 12.0, **kind) for s in args.seeds]
    trace, test = held_out(test_log)
    preps = [prepared(log, args.work, args.holdout) for log in logs]
    drives = [TerrainDataset(**{f: p["terrain"].arrays[f] for f in ARRAY_FIELDS}) for p in preps]
    rows = []

    def score(scheme, k, clf, planner=None, events=None):
        truth = test.labels(clf.positive_threshold)
        row = {
            **kind,
            "miles": args.miles,
            "scheme": scheme,
            "drives": k,
            "train_events": events,
            "auroc": round(float(roc_auc_score(truth, clf.decision_function(test))), 4),
            "objective": round(float(clf.objective_), 4),
        }
        if planner is not None:
            row["planner_loss"] = round(planner_loss(planner, trace), 4)
            row["alpha_g"] = round(planner.alpha_g, 4)
            row["beta_mph_s"] = round(planner.beta_mph_s, 4)
        rows.append(row)
        print(format_table([row]), flush=True)

    t0, load0 = time.perf_counter(), os.getloadavg()
    if "bundle-1" in args.schemes:  # format 1's update: the tails stay held out, never learned
        from learn2drive.speed import fit_to_human

        terrain = TerrainLearner(holdout=args.holdout, restarts=1)
        first = terrain.learn_prepared([preps[0]["terrain"]])
        clf, train = first.model.models["self-supervised"], first.model.train
        traces = []
        for k, p in enumerate(preps, 1):
            if k > 1:
                new = TerrainDataset.concat(terrain._split([p["terrain"]])[0])
                online = OnlineRoughnessLearner(clf, update_every=len(train) + len(new))
                online.partial_fit(train)
                online.partial_fit(new)
                train = TerrainDataset.concat([train, new])
            traces.append(SpeedLearner._trace(p["speed"]))
            planner = fit_to_human(traces).planner
            score("bundle-1", k, clf, planner, len(train))
    if "bundle" in args.schemes:
        terrain = TerrainLearner(holdout=args.holdout, restarts=1)
        speed = SpeedLearner()
        t = s = None
        for k, p in enumerate(preps, 1):
            if t is None:
                t = terrain.learn_prepared([p["terrain"]])
                s = speed.learn_prepared([p["speed"]])
            else:
                t = terrain.update_prepared(t, [p["terrain"]])
                s = speed.update_prepared(s, [p["speed"]])
            clf = t.model.models["self-supervised"]
            score("bundle", k, clf, s.model.planner, len(t.model.train))
    if "online" in args.schemes:
        online = OnlineRoughnessLearner(RoughnessClassifier(random_state=0), update_every=1)
        for k, d in enumerate(drives, 1):
            online.partial_fit(d)
            score("online", k, online.classifier, None, online.n_events_)
    if "scratch" in args.schemes:
        for k in range(1, len(drives) + 1):
            seen = TerrainDataset.concat(drives[:k])
            clf = RoughnessClassifier(random_state=0, n_sweeps=4).fit(seen)
            score("scratch", k, clf, None, len(seen))
    out = RESULTS / "learn_update_isolate.json"
    doc = json.loads(out.read_text()) if out.exists() else {"runs": []}
    doc["runs"].append(
        {
            "settings": {**vars(args), "work": str(args.work)},
            "test": {"log": test_log.name, "events": len(test)},
            "positives_per_drive": [int(d.labels().sum()) for d in drives],
            "events_per_drive": [len(d) for d in drives],
            "wall_s": round(time.perf_counter() - t0, 1),
            "load_1_5_15_start": [round(x, 2) for x in load0],
            "load_1_5_15_end": [round(x, 2) for x in os.getloadavg()],
            "rows": rows,
        }
    )
    outputs.write_json(out, doc)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
