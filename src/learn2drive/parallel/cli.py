"""``learn2drive cluster ...``: see where work would run; k-means over descriptor shards on it.

Other parts' commands take the same ``--scheduler`` / ``--workers`` options through
:func:`add_scheduler_option` and open the client with :func:`client_from_args`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from learn2drive.errors import ParameterError
from learn2drive.parallel.cluster import LOCAL_MODES, SCHEDULER_ENV, client_for, describe, resolve_scheduler
from learn2drive.parallel.kmeans import DistributedKMeans


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_scheduler_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--scheduler ADDR`` and ``--workers N`` to ``parser`` (for any command that runs on Dask)."""
    group = parser.add_argument_group("where work runs")
    group.add_argument("--scheduler", metavar="ADDR", default=None,
                       help=f"a running Dask scheduler (tcp://host:8786), or {' / '.join(LOCAL_MODES)}; "
                            f"default ${SCHEDULER_ENV}, else a local cluster of one process per core")
    group.add_argument("--workers", metavar="N", type=_positive_int, default=None,
                       help="workers of the local cluster (default: one per core); not with an address")


def client_from_args(args):
    """``with client_from_args(args) as client:`` for a parser given :func:`add_scheduler_option`."""
    return client_for(args.scheduler, n_workers=args.workers)


def register(sub) -> None:
    p = sub.add_parser("cluster", help="the Dask cluster that heavy stages run on")
    csub = p.add_subparsers(dest="cluster_command", required=True, metavar="COMMAND")

    info = csub.add_parser("info", help="scheduler address, workers, threads and memory")
    add_scheduler_option(info)
    info.add_argument("--json", action="store_true", help="print as JSON")
    info.set_defaults(func=run_info)

    km = csub.add_parser("kmeans", help="a k-means codebook over descriptor shards (.npy / .npz), data left in place")
    km.add_argument("shards", nargs="+", help="shard files, read by the workers (a shared file system on a cluster)")
    km.add_argument("--k", type=_positive_int, required=True, help="number of centres (thesis: 100 / 1000 / 5000)")
    km.add_argument("--array-key", default=None, help="member of the .npz files holding the descriptors")
    km.add_argument("--max-iter", type=_positive_int, default=100)
    km.add_argument("--seed", type=int, default=0)
    km.add_argument("--out", required=True, type=Path, help="where to write the centres (.npz)")
    add_scheduler_option(km)
    km.set_defaults(func=run_kmeans)


def run_info(args) -> int:
    resolve_scheduler(args.scheduler)  # a bad address fails here, with a clear message
    with client_from_args(args) as client:
        info = describe(client)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"scheduler {info['scheduler']}: {info['n_workers']} worker(s), {info['threads']} thread(s)")
    for w in info["workers"]:
        memory = f"{w['memory_limit'] / 2**30:.1f} GiB" if w["memory_limit"] else "no limit"
        print(f"  {w['address']}  threads {w['threads']}  memory {memory}")
    return 0


def run_kmeans(args) -> int:
    missing = [s for s in args.shards if not Path(s).is_file()]
    if missing:
        raise ParameterError(f"shard file(s) not found: {', '.join(missing[:5])}")
    model = DistributedKMeans(n_clusters=args.k, max_iter=args.max_iter, seed=args.seed)
    with client_from_args(args) as client:
        print(f"[cluster] k-means K={args.k} over {len(args.shards)} shard(s) on {client.scheduler.address}",
              file=sys.stderr, flush=True)
        model.fit([str(Path(s).resolve()) for s in args.shards], client=client, array_key=args.array_key)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "wb") as fh:
        np.savez(fh, centres=model.cluster_centers_, counts=model.counts_)
    print(f"{model.n_samples_} points, {args.k} centres, {model.n_iter_} iteration(s), inertia {model.inertia_:.6g}"
          f" -> {args.out}")
    return 0
