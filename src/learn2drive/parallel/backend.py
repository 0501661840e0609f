"""A part's own joblib-parallel function, run as Dask tasks: the other way (beside
:func:`~learn2drive.parallel.shards.map_shards`) for a part's stage to take a ``client``.

``with joblib_backend(client) as n_jobs: part_function(..., n_jobs=n_jobs)``: inside the block every
``joblib.Parallel`` call of the part runs its jobs as tasks on ``client``'s cluster (joblib's Dask
backend: the arguments go to the workers once per call, not once per job). ``client=None`` runs the
part here with ``n_jobs=1`` and imports no Dask, so the serial path is the part's own.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def joblib_backend(client=None) -> Iterator[int]:
    """The ``n_jobs`` to pass inside the block: 1 here (``client=None``), else -1 (every job a Dask
    task on ``client``, as many at once as its cluster has threads)."""
    if client is None:
        yield 1
        return
    import joblib

    with client.as_current(), joblib.parallel_config(backend="dask"):
        yield -1
