"""Scale-out on Dask: one switch for where work runs, per-shard results on disk, distributed k-means.

``get_client(scheduler)`` connects to a running Dask cluster (``tcp://host:8786`` or
``$LEARN2DRIVE_SCHEDULER``) or starts a local one; :func:`map_shards` runs one function per shard
(:func:`map_shard_batches`: several shards per task) and keeps each result in its own file;
:class:`DistributedKMeans` clusters descriptors without gathering them; :mod:`learn2drive.parallel.jobs`
runs the heavy stages of the other parts through these.
"""

import importlib

#: Where each public name lives; imported on first use (PEP 562), so importing this package -- as every
#: ``learn2drive`` command does to build its parser -- does not import Dask.
_HOMES = {**dict.fromkeys(("SCHEDULER_ENV", "client_for", "describe", "get_client", "limit_worker_threads",
                           "machine_cores", "resolve_scheduler"), "cluster"),
          "DistributedKMeans": "kmeans",
          **dict.fromkeys(("CODECS", "Codec", "ShardError", "map_shard_batches", "map_shards", "shard_path"),
                         "shards")}

__all__ = ["CODECS", "Codec", "DistributedKMeans", "SCHEDULER_ENV", "ShardError", "client_for", "describe",
           "get_client", "limit_worker_threads", "machine_cores", "map_shard_batches", "map_shards", "resolve_scheduler",
           "shard_path"]


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(importlib.import_module(f"learn2drive.parallel.{_HOMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
