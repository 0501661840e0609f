"""map_shards: one file per shard, atomic, skipped on rerun, the same bytes serial and parallel."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.parallel import Codec, ShardError, map_shard_batches, map_shards, shard_path
from learn2drive.parallel import shards as shards_module
from tests.parallel import _tasks

SHARDS = {f"drive-{i:02d}": (100 + i, 50 + 7 * i) for i in range(8)}


def _file_bytes(folder: Path) -> dict[str, bytes]:
    """The shard files of a folder; a worker killed mid-write may leave its hidden .tmp file behind,
    which never counts as a result."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if not p.name.startswith(".")}


def test_parallel_results_and_files_equal_serial(tmp_path, dask_client):
    serial = map_shards(_tasks.noisy_stats, SHARDS, tmp_path / "serial", kwargs={"scale": 2.5})
    parallel = map_shards(
        _tasks.noisy_stats, SHARDS, tmp_path / "parallel", dask_client, kwargs={"scale": 2.5}
    )
    assert len(serial) == len(parallel) == len(SHARDS)
    for a, b, (seed, n) in zip(serial, parallel, SHARDS.values()):
        assert a.keys() == b.keys() == {"mean", "cov", "n"}
        for k in a:
            assert a[k].tobytes() == b[k].tobytes() and a[k].dtype == b[k].dtype
        assert int(a["n"]) == n
    assert _file_bytes(tmp_path / "serial") == _file_bytes(tmp_path / "parallel")
    assert sorted(p.name for p in (tmp_path / "serial").iterdir()) == sorted(
        f"{k}.npz" for k in SHARDS
    )


def test_results_come_back_in_shard_order(tmp_path, dask_client):
    sizes = [9, 1, 5, 3, 7]  # the slow first shard finishes last
    shards = [(f"s{i}", n) for i, n in enumerate(sizes)]
    out = map_shards(_tasks.slow_square, shards, tmp_path, dask_client, kwargs={"delay": 0.0})
    assert [len(r) for r in out] == sizes
    np.testing.assert_array_equal(out[0], np.arange(9.0) ** 2)


@pytest.mark.parametrize("use_cluster", [False, True])
def test_rerun_skips_finished_shards(tmp_path, dask_client, use_cluster):
    client = dask_client if use_cluster else None
    first = map_shards(_tasks.noisy_stats, SHARDS, tmp_path, client)
    again = map_shards(
        _tasks.explode, SHARDS, tmp_path, client
    )  # would fail if any shard ran again
    for a, b in zip(first, again):
        assert all(np.array_equal(a[k], b[k]) for k in a)


def test_rerun_computes_only_missing_shards_on_workers(tmp_path, dask_client):
    keys = list(SHARDS)
    map_shards(_tasks.noisy_stats, SHARDS, tmp_path)
    shard_path(tmp_path, keys[3]).unlink()
    before = {k: os.stat(shard_path(tmp_path, k)).st_mtime_ns for k in keys if k != keys[3]}
    with pytest.raises(ShardError) as info:
        map_shards(_tasks.explode, SHARDS, tmp_path, dask_client)
    assert list(info.value.failures) == [keys[3]]
    after = map_shards(_tasks.noisy_stats, SHARDS, tmp_path, dask_client)
    assert {k: os.stat(shard_path(tmp_path, k)).st_mtime_ns for k in before} == before
    assert after[3]["cov"].shape == (4, 4)


def test_worker_side_skip_when_the_client_cannot_see_the_file(tmp_path, dask_client):
    """The task itself reuses an existing file, so a rescheduled shard is read, not recomputed."""
    import functools

    from learn2drive.parallel.shards import CODECS, _each, run_batch

    map_shards(_tasks.noisy_stats, SHARDS, tmp_path)
    key, item = next(iter(SHARDS.items()))
    path = str(shard_path(tmp_path, key))
    before = os.stat(path).st_mtime_ns
    got = dask_client.submit(
        run_batch, functools.partial(_each, _tasks.explode), [item], [path], CODECS["npz"], None
    ).result()
    assert got == [path] and os.stat(path).st_mtime_ns == before


def test_results_come_through_a_worker_when_the_client_cannot_see_the_files(
    tmp_path, dask_client, monkeypatch
):
    """A client away from the shared file system gets the same results, read by the workers."""
    serial = map_shards(_tasks.noisy_stats, SHARDS, tmp_path / "s")
    monkeypatch.setattr(shards_module, "_read", lambda *a: pytest.fail("read on the client"))
    real_exists = Path.exists
    monkeypatch.setattr(
        Path, "exists", lambda p: False if p.suffix == ".npz" else real_exists(p)
    )  # this process only
    par = map_shards(_tasks.noisy_stats, SHARDS, tmp_path / "p", dask_client)
    monkeypatch.undo()
    for a, b in zip(serial, par):
        assert all(a[k].tobytes() == b[k].tobytes() for k in a)
    assert _file_bytes(tmp_path / "s") == _file_bytes(tmp_path / "p")


@pytest.mark.parametrize("use_cluster", [False, True])
def test_one_failing_shard_leaves_the_others_written(tmp_path, dask_client, use_cluster):
    shards = {f"k{i}": i for i in range(5)}
    with pytest.raises(ShardError, match="'k2'.*two is not allowed") as info:
        map_shards(_tasks.fail_on_two, shards, tmp_path, dask_client if use_cluster else None)
    assert isinstance(info.value.__cause__, ValueError)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "k0.npz",
        "k1.npz",
        "k3.npz",
        "k4.npz",
    ]  # no temp files


def test_json_results_are_the_same_fresh_and_reread(tmp_path, dask_client):
    shards = [(f"r{i}", i) for i in range(5)]
    fresh = map_shards(_tasks.as_record, shards, tmp_path, dask_client, fmt="json")
    reread = map_shards(_tasks.explode, shards, tmp_path, dask_client, fmt="json")
    assert fresh[1] == reread[1] == {"key": 1, "pair": [1, 0.1], "nan": 1}
    assert np.isnan(fresh[3]["nan"]) and np.isnan(reread[3]["nan"])
    assert json.loads((tmp_path / "r2.json").read_text())["pair"] == [2, 0.2]


def test_single_array_round_trips_as_an_array(tmp_path):
    out = map_shards(_tasks.slow_square, {"a": 4}, tmp_path)
    assert isinstance(out[0], np.ndarray)
    assert isinstance(map_shards(_tasks.explode, {"a": 4}, tmp_path)[0], np.ndarray)


def test_gather_false_returns_paths(tmp_path, dask_client):
    paths = map_shards(_tasks.slow_square, {"a": 3, "b": 2}, tmp_path, dask_client, gather=False)
    assert paths == [str(tmp_path / "a.npz"), str(tmp_path / "b.npz")]
    np.testing.assert_array_equal(np.load(paths[1])["__array__"], [0.0, 1.0])


def test_custom_codec(tmp_path, dask_client):
    codec = Codec(
        ".txt",
        lambda obj, p: Path(p).write_text(" ".join(map(str, obj))),
        lambda p: [float(v) for v in Path(p).read_text().split()],
    )
    out = map_shards(_tasks.slow_square, {"a": 3}, tmp_path, dask_client, fmt=codec)
    assert out == [[0.0, 1.0, 4.0]] and (tmp_path / "a.txt").exists()


def test_corrupt_result_file_names_the_file(tmp_path):
    (tmp_path / "a.npz").write_bytes(b"not a zip")
    with pytest.raises(ShardError, match="a.npz") as info:
        map_shards(_tasks.slow_square, {"a": 3}, tmp_path)
    assert isinstance(info.value.__cause__, DataFormatError)


@pytest.mark.parametrize(
    "shards, match",
    [
        ({"../up": 1}, "file-name-safe"),
        ({".hidden": 1}, "file-name-safe"),
        ({"": 1}, "file-name-safe"),
        ([("a", 1), ("a", 2)], "twice"),
        ([("a", 1, 2)], "pair"),
        ({3: 1}, "file-name-safe"),
    ],
)
def test_bad_shard_keys_are_refused_before_work(tmp_path, shards, match):
    with pytest.raises(ParameterError, match=match):
        map_shards(_tasks.explode, shards, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_bad_format_and_result(tmp_path):
    with pytest.raises(ParameterError, match="fmt"):
        map_shards(_tasks.slow_square, {"a": 1}, tmp_path, fmt="parquet")
    with pytest.raises(ShardError, match="dict of arrays"):
        map_shards(_tasks.as_list, {"a": 1}, tmp_path)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("scatter", [False, True])
def test_killing_a_worker_mid_run_gives_the_same_result(
    tmp_path, dask_client, monkeypatch, scatter
):
    """SIGKILL one worker process while shards run: Dask reruns its shard, the result is unchanged,
    whether the shared kwargs travelled inside each task or were scattered to every worker."""
    if scatter:
        monkeypatch.setattr(shards_module, "SCATTER_BYTES", 0)
    shards = {f"s{i:02d}": 20 + i for i in range(12)}
    expected = map_shards(_tasks.slow_square, shards, tmp_path / "serial")
    victim = dask_client.run(os.getpid)[sorted(dask_client.scheduler_info()["workers"])[0]]
    out: dict = {}
    runner = threading.Thread(
        target=lambda: out.setdefault(
            "r",
            map_shards(
                _tasks.slow_square, shards, tmp_path / "par", dask_client, kwargs={"delay": 0.2}
            ),
        )
    )
    runner.start()
    deadline = time.monotonic() + 30
    while not any((tmp_path / "par").glob("*.npz")) and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(victim, signal.SIGKILL)  # mid-run: some shards written, the rest pending or running
    written_at_kill = len(list((tmp_path / "par").glob("*.npz")))
    runner.join(60)
    assert not runner.is_alive()
    dask_client.wait_for_workers(2, timeout=120)  # the nanny restarts the worker for the next tests
    assert 0 < written_at_kill < len(shards)
    assert len(out["r"]) == len(shards)
    for a, b in zip(expected, out["r"]):
        assert a.tobytes() == b.tobytes()
    assert _file_bytes(tmp_path / "serial") == _file_bytes(tmp_path / "par")


BATCH_SHARDS = {f"b{i}": 10 + i for i in range(6)}


@pytest.mark.parametrize("use_cluster", [False, True])
def test_batches_give_the_files_and_results_of_one_shard_tasks(tmp_path, dask_client, use_cluster):
    client = dask_client if use_cluster else None
    single = map_shards(_tasks.slow_square, BATCH_SHARDS, tmp_path / "single")
    batched = map_shard_batches(
        _tasks.squares,
        BATCH_SHARDS,
        [["b0", "b1", "b2"], ["b3"], ["b4", "b5"]],
        tmp_path / "batched",
        client,
    )
    assert [r.tobytes() for r in batched] == [r.tobytes() for r in single]
    assert _file_bytes(tmp_path / "batched") == _file_bytes(tmp_path / "single")


@pytest.mark.parametrize("use_cluster", [False, True])
def test_a_batch_reruns_only_its_missing_shards(tmp_path, dask_client, use_cluster):
    client = dask_client if use_cluster else None
    batches = [list(BATCH_SHARDS)]
    first = map_shard_batches(_tasks.squares, BATCH_SHARDS, batches, tmp_path, client)
    map_shard_batches(
        _tasks.explode_batch, BATCH_SHARDS, batches, tmp_path, client
    )  # all done: nothing runs
    shard_path(tmp_path, "b2").unlink()
    kept = {k: os.stat(shard_path(tmp_path, k)).st_mtime_ns for k in BATCH_SHARDS if k != "b2"}
    calls = tmp_path / "calls.txt"
    again = map_shard_batches(
        _tasks.squares_logged, BATCH_SHARDS, batches, tmp_path, client, kwargs={"log": str(calls)}
    )
    assert calls.read_text().split() == [
        "12"
    ]  # the batch function got only the missing shard's input
    assert {k: os.stat(shard_path(tmp_path, k)).st_mtime_ns for k in kept} == kept
    assert [r.tobytes() for r in again] == [r.tobytes() for r in first]


@pytest.mark.parametrize("use_cluster", [False, True])
def test_a_failing_shard_in_a_batch_leaves_the_batch_others_written(
    tmp_path, dask_client, use_cluster
):
    with pytest.raises(ShardError, match="'b2'.*12 is not allowed") as info:
        map_shard_batches(
            _tasks.squares,
            BATCH_SHARDS,
            [list(BATCH_SHARDS)],
            tmp_path,
            dask_client if use_cluster else None,
            kwargs={"fail_on": 12},
        )
    assert list(info.value.failures) == ["b2"] and isinstance(info.value.__cause__, ValueError)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "b0.npz",
        "b1.npz",
        "b3.npz",
        "b4.npz",
        "b5.npz",
    ]


def test_a_batch_function_must_yield_one_result_per_shard(tmp_path):
    with pytest.raises(ShardError, match="'b5'.*yielded 5 results for a batch of 6"):
        map_shard_batches(_tasks.too_few, BATCH_SHARDS, [list(BATCH_SHARDS)], tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 5


@pytest.mark.parametrize(
    "batches, match",
    [
        ([["b0", "b1", "b2"], ["b3", "b4"]], "no batch"),
        ([list(BATCH_SHARDS), ["b0"]], "more than one"),
        ([list(BATCH_SHARDS), []], "empty"),
        ([list(BATCH_SHARDS) + ["zz"]], "not shards"),
    ],
)
def test_bad_batches_are_refused_before_work(tmp_path, batches, match):
    with pytest.raises(ParameterError, match=match):
        map_shard_batches(_tasks.explode_batch, BATCH_SHARDS, batches, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_killing_a_worker_mid_batch_gives_the_same_result(tmp_path, dask_client):
    """SIGKILL one worker while both run a batch: Dask reruns its batch elsewhere, which skips the
    shards it had written; results and files are those of the serial run."""
    shards = {f"s{i:02d}": 20 + i for i in range(10)}
    batches = [list(shards)[:5], list(shards)[5:]]
    expected = map_shard_batches(_tasks.squares, shards, batches, tmp_path / "serial")
    victim = dask_client.run(os.getpid)[sorted(dask_client.scheduler_info()["workers"])[0]]
    out: dict = {}
    runner = threading.Thread(
        target=lambda: out.setdefault(
            "r",
            map_shard_batches(
                _tasks.squares,
                shards,
                batches,
                tmp_path / "par",
                dask_client,
                kwargs={"delay": 0.3},
            ),
        )
    )
    runner.start()
    deadline = time.monotonic() + 30
    while len(list((tmp_path / "par").glob("*.npz"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(victim, signal.SIGKILL)
    written_at_kill = len(list((tmp_path / "par").glob("*.npz")))
    runner.join(60)
    assert not runner.is_alive()
    dask_client.wait_for_workers(2, timeout=120)
    assert 0 < written_at_kill < len(shards)
    assert [r.tobytes() for r in out["r"]] == [r.tobytes() for r in expected]
    assert _file_bytes(tmp_path / "serial") == _file_bytes(tmp_path / "par")


@pytest.mark.parametrize("scatter", [False, True])
def test_as_many_batches_as_workers_run_one_on_each(tmp_path, dask_client, monkeypatch, scatter):
    """Two tasks on two idle workers start on both at once, with kwargs inside the tasks or
    scattered (a kwargs task of their own would make the scheduler put both where that task ran)."""
    from distributed import get_task_stream

    if scatter:
        monkeypatch.setattr(shards_module, "SCATTER_BYTES", 0)
    with get_task_stream(dask_client) as ts:
        map_shard_batches(
            _tasks.squares,
            BATCH_SHARDS,
            [list(BATCH_SHARDS)[:3], list(BATCH_SHARDS)[3:]],
            tmp_path,
            dask_client,
            kwargs={"delay": 0.1},
        )
    batches = [t for t in ts.data if t["key"].startswith("squares-")]
    assert len(batches) == 2 and len({t["worker"] for t in batches}) == 2
    (_, first_stop), (second_start, _) = sorted(
        (ss["start"], ss["stop"])
        for t in batches
        for ss in t["startstops"]
        if ss["action"] == "compute"
    )
    assert second_start < first_stop  # the second did not wait for the first (each takes 0.3 s)
