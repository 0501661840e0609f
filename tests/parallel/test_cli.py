"""``learn2drive cluster ...`` and the shared --scheduler option."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from learn2drive.cli import main
from learn2drive.parallel import DistributedKMeans
from learn2drive.parallel.cli import add_scheduler_option


def test_scheduler_option_for_other_commands():
    parser = argparse.ArgumentParser()
    add_scheduler_option(parser)
    args = parser.parse_args(["--scheduler", "tcp://127.0.0.1:8786", "--workers", "3"])
    assert (args.scheduler, args.workers) == ("tcp://127.0.0.1:8786", 3)
    assert parser.parse_args([]).scheduler is None
    with pytest.raises(SystemExit):
        parser.parse_args(["--workers", "0"])


def test_cluster_info_on_a_running_cluster(dask_client, capsys):
    assert main(["cluster", "info", "--scheduler", dask_client.scheduler.address, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["scheduler"] == dask_client.scheduler.address and info["n_workers"] == 2


def test_cluster_info_local_threads(capsys):
    assert main(["cluster", "info", "--scheduler", "threads", "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert "2 worker(s), 2 thread(s)" in out


def test_cluster_info_bad_address_is_one_line(capsys):
    assert main(["cluster", "info", "--scheduler", "http://nowhere"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("learn2drive: error: scheduler") and err.count("\n") == 1


def test_cluster_kmeans_writes_the_same_centres_as_the_library(tmp_path, dask_client, capsys):
    rng = np.random.default_rng(0)
    paths = []
    for i in range(3):
        np.save(tmp_path / f"s{i}.npy", rng.normal(size=(200, 4)) + 5 * (i % 2))
        paths.append(str(tmp_path / f"s{i}.npy"))
    out = tmp_path / "codebook.npz"
    assert main(["cluster", "kmeans", *paths, "--k", "4", "--seed", "2", "--max-iter", "5", "--out", str(out),
                 "--scheduler", dask_client.scheduler.address]) == 0
    ref = DistributedKMeans(n_clusters=4, seed=2, max_iter=5).fit(paths)
    with np.load(out) as z:
        assert z["centres"].tobytes() == ref.cluster_centers_.tobytes()
    assert "600 points, 4 centres" in capsys.readouterr().out


def test_cluster_kmeans_missing_file(tmp_path, capsys):
    assert main(["cluster", "kmeans", str(tmp_path / "none.npy"), "--k", "2", "--out", str(tmp_path / "c.npz"),
                 "--scheduler", "threads"]) == 2
    assert "none.npy" in capsys.readouterr().err
