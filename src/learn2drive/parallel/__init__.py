"""Scale-out on Dask: one switch for where work runs, per-shard results on disk, distributed k-means.

``get_client(scheduler)`` connects to a running Dask cluster (``tcp://host:8786`` or
``$LEARN2DRIVE_SCHEDULER``) or starts a local one; :func:`map_shards` runs one function per shard and
keeps each result in its own file; :class:`DistributedKMeans` clusters descriptors without gathering
them; :mod:`learn2drive.parallel.jobs` runs the heavy stages of the other parts through these.
"""

from learn2drive.parallel.cluster import (SCHEDULER_ENV, client_for, describe, get_client, limit_worker_threads,
                                         machine_cores, resolve_scheduler)
from learn2drive.parallel.kmeans import DistributedKMeans
from learn2drive.parallel.shards import CODECS, Codec, ShardError, map_shards, shard_path

__all__ = ["CODECS", "Codec", "DistributedKMeans", "SCHEDULER_ENV", "ShardError", "client_for", "describe",
           "get_client", "limit_worker_threads", "machine_cores", "map_shards", "resolve_scheduler", "shard_path"]
