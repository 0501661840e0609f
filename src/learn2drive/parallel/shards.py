"""Run one function over many shards (drives, videos, image batches), one result file per shard.

Each shard's result is written where it was computed, atomically (a temporary file in the same folder,
then :func:`os.replace`), to ``out_dir/<key><suffix>``. So a lost worker costs only the shards it was
running (Dask reschedules them), a crashed or interrupted run keeps every finished shard, and a rerun
skips shards whose file exists. Results come back in the order of ``shards``.

With ``client=None`` the same task runs here, shard after shard: the serial path that the parallel one
must match byte for byte.

On a cluster, ``out_dir`` must be a folder every worker can write (a shared file system: NFS, Lustre,
a Kubernetes persistent volume) and the function must be importable there (``learn2drive`` installed
on the workers).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import uuid
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from dask.base import tokenize

from learn2drive.errors import DataFormatError, Learn2DriveError, ParameterError

#: ``kwargs`` larger than this are scattered to every worker instead of travelling in the task graph.
SCATTER_BYTES = 8 * 2**20

_KEY = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,200}$")
_ARRAY = "__array__"  # npz member that marks a result that was a single array


class ShardError(Learn2DriveError):
    """One or more shards failed; every other shard ran to the end and its file was written."""

    def __init__(self, failures: dict[str, BaseException], n_shards: int):
        self.failures = failures
        first_key, first = next(iter(failures.items()))
        more = f" (and {len(failures) - 1} more of {n_shards} shards)" if len(failures) > 1 else ""
        super().__init__(f"shard {first_key!r}: {type(first).__name__}: {first}{more}")


@dataclasses.dataclass(frozen=True)
class Codec:
    """How a shard result goes to disk and back: ``write(obj, path)`` and ``read(path) -> obj``.

    ``read(write(x))`` is what :func:`map_shards` returns, fresh or skipped, so both must agree."""

    suffix: str
    write: Callable[[Any, Path], Any]
    read: Callable[[Path], Any]


def _write_npz(result, path: Path) -> None:
    if isinstance(result, np.ndarray):
        result = {_ARRAY: result}
    if not isinstance(result, Mapping) or not all(isinstance(k, str) for k in result):
        raise ParameterError(f"an npz shard result must be an array or a dict of arrays, not {type(result).__name__}")
    arrays = {k: np.asarray(v) for k, v in result.items()}
    bad = [k for k, v in arrays.items() if v.dtype == object]
    if bad:
        raise ParameterError(f"npz shard result: {bad} are not numeric arrays")
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _read_npz(path: Path):
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise DataFormatError(path, f"not a readable shard result: {exc}") from exc
    return arrays[_ARRAY] if list(arrays) == [_ARRAY] else arrays


def _write_json(result, path: Path) -> None:
    text = json.dumps(result)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def _read_json(path: Path):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError) as exc:
        raise DataFormatError(path, f"not a readable shard result: {exc}") from exc


#: Built-in codecs: a dict of arrays (or one array) as ``.npz``; plain data as ``.json``.
CODECS: dict[str, Codec] = {
    "npz": Codec(".npz", _write_npz, _read_npz),
    "json": Codec(".json", _write_json, _read_json),
}


def shard_path(out_dir, key: str, fmt: str | Codec = "npz") -> Path:
    """Where :func:`map_shards` puts the result of shard ``key``."""
    return Path(out_dir) / f"{key}{_codec(fmt).suffix}"


def _codec(fmt) -> Codec:
    if isinstance(fmt, Codec):
        return fmt
    if fmt not in CODECS:
        raise ParameterError(f"fmt must be one of {sorted(CODECS)} or a Codec, not {fmt!r}")
    return CODECS[fmt]


def _as_pairs(shards) -> list[tuple[str, Any]]:
    pairs = list(shards.items()) if isinstance(shards, Mapping) else list(shards)
    seen = set()
    for i, pair in enumerate(pairs):
        if not (isinstance(pair, tuple) and len(pair) == 2):
            raise ParameterError(f"shards: item {i} is not a (key, input) pair")
        key = pair[0]
        if not isinstance(key, str) or not _KEY.match(key):
            raise ParameterError(f"shards: key {key!r} (item {i}) must be a file-name-safe string "
                                 "(letters, digits, '_', '-', '.'; not starting with '.')")
        if key in seen:
            raise ParameterError(f"shards: key {key!r} appears twice")
        seen.add(key)
    return pairs


def run_shard(func: Callable, item, path: str, codec: Codec, common: dict | None, gather: bool):
    """The task of one shard: reuse ``path`` if it exists, else compute, write atomically, read back."""
    target = Path(path)
    if not target.exists():
        result = func(item, **(common or {}))
        tmp = target.with_name(f".{target.stem}.{uuid.uuid4().hex}.tmp{codec.suffix}")
        try:
            codec.write(result, tmp)
            os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)
    return codec.read(target) if gather else str(target)


def map_shards(func: Callable, shards: Mapping[str, Any] | Iterable[tuple[str, Any]], out_dir, client=None, *,
               fmt: str | Codec = "npz", kwargs: dict | None = None, gather: bool = True,
               progress: bool = False, desc: str | None = None) -> list:
    """``[func(input, **kwargs) for key, input in shards]``, one shard per Dask task, kept on disk.

    Parameters
    ----------
    func : a module-level function of one shard's input (and ``kwargs``).
    shards : ``{key: input}`` or ``(key, input)`` pairs; ``key`` names the file (``out_dir/<key>.npz``).
    out_dir : folder of the per-shard results (created).
    client : a :class:`distributed.Client`, or None to run here, in order.
    fmt : ``"npz"`` (a dict of arrays, or one array), ``"json"``, or a :class:`Codec`.
    kwargs : the same keyword arguments for every shard; sent to the cluster once (large ones, over
        :data:`SCATTER_BYTES`, straight to every worker).
    gather : return the results (read back from their files); False returns the file paths and leaves
        the data where it is (for large per-shard outputs that later stages read on the workers).
    progress : a tqdm progress bar on stderr.

    Raises :class:`ShardError` after all other shards finished when some shard failed.
    """
    codec = _codec(fmt)
    pairs = _as_pairs(shards)
    if not callable(func):
        raise ParameterError(f"func must be callable, not {type(func).__name__}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [str(shard_path(out, key, codec)) for key, _ in pairs]
    results: list = [None] * len(pairs)
    failures: dict[int, BaseException] = {}
    bar = _progress(progress, len(pairs), desc or getattr(func, "__name__", "shards"))
    try:
        if client is None:
            for i, (_, item) in enumerate(pairs):
                try:
                    results[i] = run_shard(func, item, paths[i], codec, kwargs, gather)
                except Exception as exc:  # noqa: BLE001 - reported with its shard below
                    failures[i] = exc
                bar.update(1)
        else:
            _run_on_cluster(client, func, pairs, paths, codec, kwargs, gather, results, failures, bar)
    finally:
        bar.close()
    if failures:
        raise ShardError({pairs[i][0]: failures[i] for i in sorted(failures)}, len(pairs)) from failures[min(failures)]
    return results


def _run_on_cluster(client, func, pairs, paths, codec, kwargs, gather, results, failures, bar) -> None:
    from distributed import as_completed

    todo = []
    for i, path in enumerate(paths):
        if Path(path).exists():  # finished in an earlier run (when this machine sees out_dir)
            results[i] = codec.read(Path(path)) if gather else path
            bar.update(1)
        else:
            todo.append(i)
    if not todo:
        return
    common = _share(client, kwargs) if kwargs else None
    name = getattr(func, "__name__", "shard")
    futures = {client.submit(run_shard, func, pairs[i][1], paths[i], codec, common, gather,
                             key=f"{name}-{pairs[i][0]}-{tokenize(func, pairs[i][1], paths[i], codec, gather)}"): i
               for i in todo}
    for future in as_completed(futures):
        i = futures[future]
        try:
            results[i] = future.result()
        except Exception as exc:  # noqa: BLE001 - includes KilledWorker for a shard that kills workers
            failures[i] = exc
        future.release()
        bar.update(1)


def _share(client, kwargs: dict):
    """``kwargs`` on the cluster once. Small: a task of their own in the graph (recomputed if its
    worker is lost). Large: sent straight to every worker (not through the scheduler), so losing a
    worker leaves the other copies."""
    from dask.sizeof import sizeof

    if sizeof(kwargs) > SCATTER_BYTES:
        return client.scatter([kwargs], broadcast=True, hash=False)[0]
    return client.submit(dict, kwargs, key=f"shard-kwargs-{tokenize(kwargs)}")


def _progress(enabled: bool, total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="shard", disable=not enabled, leave=False)
