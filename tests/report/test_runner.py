"""The runner: resume by result.json, atomic results, failures and unsupported experiments
reported."""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
import types

import pytest

from learn2drive import _lazy
from learn2drive.errors import ParameterError
from learn2drive.report.runner import reproduce
from tests.report.fakes import gaussian_experiment


def test_result_json_holds_parameters_seed_duration_machine(tmp_path):
    exp = gaussian_experiment()
    report = reproduce(None, tmp_path, seed=3, experiments=[exp])
    result = json.loads((tmp_path / "test.gauss" / "result.json").read_text())
    assert {k: v for k, v in result["key"].items() if k != "code"} == {
        "params": {"size": 200},
        "seed": 3,
        "quick": False,
        "data": {},
    }
    assert len(result["key"]["code"]) == 64
    assert result["duration_s"] >= 0
    assert result["machine"]["cpu_count"] >= 1 and result["machine"]["platform"]
    assert result["outcome"]["metrics"]["n"] == 200
    assert report["experiments"][0]["status"] == "done"
    # nothing but the finished files: the temporary files were renamed into place
    assert sorted(p.name for p in (tmp_path / "test.gauss").iterdir()) == [
        "hist.png",
        "result.json",
    ]
    assert not list(tmp_path.glob(".*tmp"))


def test_rerun_skips_finished_and_gives_identical_results(tmp_path):
    calls = []
    exps = [gaussian_experiment("test.a", calls), gaussian_experiment("test.b", calls)]
    first = reproduce(None, tmp_path, seed=1, experiments=exps)
    png = (tmp_path / "test.a" / "hist.png").read_bytes()
    second = reproduce(None, tmp_path, seed=1, experiments=exps)
    assert calls == ["test.a", "test.b"]
    assert [e["status"] for e in second["experiments"]] == ["resumed", "resumed"]
    assert [e["result"] for e in first["experiments"]] == [
        e["result"] for e in second["experiments"]
    ]
    assert (tmp_path / "test.a" / "hist.png").read_bytes() == png


def test_changed_seed_or_settings_redo_the_experiment(tmp_path):
    calls = []
    exp = gaussian_experiment("test.a", calls)
    reproduce(None, tmp_path, seed=1, experiments=[exp])
    reproduce(None, tmp_path, seed=2, experiments=[exp])
    report = reproduce(None, tmp_path, seed=2, quick=True, experiments=[exp])
    assert calls == ["test.a"] * 3
    assert report["experiments"][0]["result"]["outcome"]["metrics"]["n"] == 50


def test_same_seed_same_numbers_in_a_fresh_folder(tmp_path):
    exp = gaussian_experiment()
    a = reproduce(None, tmp_path / "a", seed=5, experiments=[exp])
    b = reproduce(None, tmp_path / "b", seed=5, experiments=[exp])
    assert a["experiments"][0]["result"]["outcome"] == b["experiments"][0]["result"]["outcome"]
    assert (tmp_path / "a/test.gauss/hist.png").read_bytes() == (
        tmp_path / "b/test.gauss/hist.png"
    ).read_bytes()


def test_unreadable_result_is_redone(tmp_path):
    calls = []
    exp = gaussian_experiment("test.a", calls)
    reproduce(None, tmp_path, experiments=[exp])
    (tmp_path / "test.a" / "result.json").write_text('{"key": ')  # cut short by a crash
    report = reproduce(None, tmp_path, experiments=[exp])
    assert calls == ["test.a", "test.a"] and report["experiments"][0]["status"] == "done"


def test_failure_is_reported_not_saved_and_retried(tmp_path):
    calls = []
    exps = [
        gaussian_experiment("test.bad", calls, fail=True),
        gaussian_experiment("test.good", calls),
    ]
    report = reproduce(None, tmp_path, experiments=exps)
    bad, good = report["experiments"]
    assert bad["status"] == "failed" and "deliberate failure" in bad["reason"]
    assert good["status"] == "done"
    assert not (tmp_path / "test.bad" / "result.json").exists()
    reproduce(None, tmp_path, experiments=exps)
    assert calls == ["test.bad", "test.good", "test.bad"]


def test_unsupported_experiments_carry_the_reason(tmp_path):
    (tmp_path / "data" / "imu").mkdir(parents=True)
    exps = [
        gaussian_experiment("test.needs_images", needs=("images/vehicles",)),
        gaussian_experiment("test.needs_imu", needs=("imu",)),
        gaussian_experiment("test.not_landed", modules=("learn2drive.no_such_part.experiments",)),
        gaussian_experiment(
            "test.no_attr", modules=("learn2drive.report.runner:no_such_function",)
        ),
    ]
    report = reproduce(tmp_path / "data", tmp_path / "out", experiments=exps)
    by = {e["name"]: e for e in report["experiments"]}
    assert by["test.needs_images"]["status"] == "unsupported"
    assert "images/vehicles" in by["test.needs_images"]["reason"]
    assert by["test.needs_imu"]["status"] == "done"
    assert by["test.needs_imu"]["result"]["key"]["data"] == {
        "imu": str((tmp_path / "data" / "imu").resolve())
    }
    assert by["test.not_landed"]["reason"].startswith(
        "cannot import learn2drive.no_such_part.experiments: "
    )
    assert "no_such_function" in by["test.no_attr"]["reason"]
    sim_only = reproduce(None, tmp_path / "out2", experiments=exps[:1])
    assert "--data" in sim_only["experiments"][0]["reason"]


def test_a_face_whose_module_cannot_be_imported_makes_its_experiment_unsupported(
    tmp_path, monkeypatch
):
    """A part's face imports a name's module on first use: when that import fails (a missing
    library), the experiment is unsupported with the reason, and the report still runs."""
    face = types.ModuleType("learn2drive_fake_part")
    monkeypatch.setitem(sys.modules, face.__name__, face)
    _lazy.package(face.__name__, {"run_it": "no_such_module"})
    exps = [gaussian_experiment("test.broken_face", modules=(f"{face.__name__}:run_it",))]
    report = reproduce(None, tmp_path / "out", experiments=exps)
    (entry,) = report["experiments"]
    assert entry["status"] == "unsupported"
    assert entry["reason"].startswith(f"cannot import {face.__name__}:run_it: ")
    assert "no_such_module" in entry["reason"]


def test_each_step_is_logged(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="learn2drive")
    reproduce(None, tmp_path, experiments=[gaussian_experiment()])
    reproduce(None, tmp_path, experiments=[gaussian_experiment()])
    text = caplog.text
    assert "[1/1] test.gauss: done in" in text and "[1/1] test.gauss: already done" in text


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_bad_seed_is_refused_before_work(tmp_path, seed):
    calls = []
    with pytest.raises(ParameterError):
        reproduce(
            None,
            tmp_path,
            seed=seed,
            experiments=[gaussian_experiment(calls=calls)],
        )
    assert calls == []


def test_missing_data_folder_is_refused(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        reproduce(
            tmp_path / "nope",
            tmp_path / "out",
            experiments=[gaussian_experiment()],
        )


def test_changed_code_is_rerun(tmp_path, monkeypatch):
    import learn2drive.report.runner as runner

    calls = []
    exp = gaussian_experiment("test.a", calls)
    reproduce(None, tmp_path, experiments=[exp])
    reproduce(None, tmp_path, experiments=[exp])
    monkeypatch.setattr(runner, "code_fingerprint", lambda e: "changed")
    reproduce(None, tmp_path, experiments=[exp])
    assert calls == ["test.a", "test.a"]


def test_fingerprint_covers_the_part_packages():
    from learn2drive.report.runner import code_fingerprint

    plain = gaussian_experiment()
    with_part = gaussian_experiment(modules=("learn2drive.report.html",))
    assert code_fingerprint(plain) != code_fingerprint(with_part)
    assert code_fingerprint(with_part) == code_fingerprint(
        gaussian_experiment(modules=("learn2drive.report.html",))
    )


def test_progress_from_inside_an_experiment_is_logged_throttled(tmp_path, caplog):
    """Off a terminal an experiment's progress is plain log lines: the first and the last of each
    stage, nothing between them within the interval (here the test's few milliseconds)."""
    from learn2drive.progress import reporter
    from learn2drive.report import Experiment, Outcome

    def run(data, out, seed, quick):
        report = reporter("batches")
        for i in range(5):
            report(i, 4, "laser")
        return Outcome(metrics={})

    caplog.set_level(logging.INFO, logger="learn2drive.progress")
    reproduce(None, tmp_path, experiments=[Experiment("test.stages", "stages", "none", run)])
    lines = [r.getMessage() for r in caplog.records if r.name == "learn2drive.progress"]
    assert lines == ["batches: laser: 0/4 (0 %)", "batches: laser: 4/4 (100 %)"]
    assert "\r" not in caplog.text


def test_report_only_runs_nothing_and_marks_stale_results(tmp_path):
    calls = []
    a, b = gaussian_experiment("test.a", calls), gaussian_experiment("test.b", calls)
    reproduce(None, tmp_path, seed=1, experiments=[a])
    report = reproduce(None, tmp_path, seed=2, experiments=[a, b], run=False)
    assert calls == ["test.a"]
    first, second = report["experiments"]
    assert first["status"] == "resumed" and "seed differ" in first["reason"]
    assert first["result"]["key"]["seed"] == 1
    assert second["status"] == "pending" and "not run" in second["reason"]


def test_one_run_per_output_folder(tmp_path):
    import os

    from learn2drive.report.runner import OutputLock

    with OutputLock(tmp_path):
        with pytest.raises(ParameterError, match=f"pid {os.getpid()}"):
            reproduce(None, tmp_path, experiments=[gaussian_experiment()])
    (tmp_path / ".lock").write_text("999999999")  # left by a killed run: taken over
    assert reproduce(None, tmp_path, experiments=[gaussian_experiment()])["experiments"]
    assert not (tmp_path / ".lock").exists()


def test_missing_figure_is_redone_or_reported(tmp_path):
    calls = []
    exp = gaussian_experiment(calls=calls)
    reproduce(None, tmp_path, experiments=[exp])
    (tmp_path / "test.gauss" / "hist.png").unlink()
    reproduce(None, tmp_path, experiments=[exp], run=False)
    assert "figure hist.png is missing" in (tmp_path / "report.html").read_text()
    report = reproduce(None, tmp_path, experiments=[exp])
    assert report["experiments"][0]["status"] == "done" and len(calls) == 2
    assert (tmp_path / "test.gauss" / "hist.png").is_file()


def _png_cases(good: bytes) -> dict[str, bytes]:
    return {
        "zero_bytes": b"",
        "not_a_png": b"GIF89a" + good[6:],
        "signature_only": good[:8],
        "half": good[: len(good) // 2],
        "no_iend": good[:-12],
        "flipped_byte": good[:-40] + bytes([good[-40] ^ 0xFF]) + good[-39:],
    }


@pytest.mark.parametrize(
    "case", ["zero_bytes", "not_a_png", "signature_only", "half", "no_iend", "flipped_byte"]
)
def test_damaged_figure_in_a_finished_folder_is_not_done(tmp_path, case, caplog):
    calls = []
    exp = gaussian_experiment(calls=calls)
    reproduce(None, tmp_path, experiments=[exp])
    png = tmp_path / "test.gauss" / "hist.png"
    good = png.read_bytes()
    png.write_bytes(_png_cases(good)[case])
    caplog.set_level(logging.INFO, logger="learn2drive")
    report = reproduce(None, tmp_path, experiments=[exp])
    assert len(calls) == 2 and report["experiments"][0]["status"] == "done"
    assert "figure hist.png is" in caplog.text and "running" in caplog.text
    assert png.read_bytes() == good  # the rerun wrote it whole again, the same bytes


def test_report_only_does_not_embed_a_damaged_figure(tmp_path):
    exp = gaussian_experiment()
    reproduce(None, tmp_path, experiments=[exp])
    (tmp_path / "test.gauss" / "hist.png").write_bytes(b"")
    report = reproduce(None, tmp_path, experiments=[exp], run=False)
    assert report["experiments"][0]["status"] == "pending"
    assert "figure hist.png is empty (0 bytes)" in report["experiments"][0]["reason"]
    assert "data:image/png;base64," not in (tmp_path / "report.html").read_text()


@pytest.mark.parametrize("figure", ["../../outside.png", "/etc/hostname", ""])
def test_result_naming_a_figure_outside_its_folder_is_not_kept(tmp_path, figure):
    calls = []
    exp = gaussian_experiment(calls=calls)
    reproduce(None, tmp_path, experiments=[exp])
    path = tmp_path / "test.gauss" / "result.json"
    result = json.loads(path.read_text())
    result["outcome"]["figures"] = [[figure, "a file of somebody else's"]]
    path.write_text(json.dumps(result))
    (tmp_path / "outside.png").write_bytes((tmp_path / "test.gauss" / "hist.png").read_bytes())
    kept = reproduce(None, tmp_path, experiments=[exp], run=False)
    assert "is not a file name inside the experiment folder" in kept["experiments"][0]["reason"]
    assert (
        "data:image/png;base64," not in (tmp_path / "report.html").read_text()
    )  # nothing embedded
    report = reproduce(None, tmp_path, experiments=[exp])
    assert (
        len(calls) == 2
        and report["experiments"][0]["result"]["outcome"]["figures"][0][0] == "hist.png"
    )


@pytest.mark.parametrize("damage", [[], {"key": 1}, {"outcome": {"figures": "x"}}, "text"])
def test_result_json_of_the_wrong_shape_is_redone(tmp_path, damage):
    calls = []
    exp = gaussian_experiment(calls=calls)
    reproduce(None, tmp_path, experiments=[exp])
    (tmp_path / "test.gauss" / "result.json").write_text(json.dumps(damage))
    report = reproduce(None, tmp_path, experiments=[exp])
    assert len(calls) == 2 and report["experiments"][0]["status"] == "done"


def test_only_merges_into_the_existing_report(tmp_path):
    calls = []
    a, b, bad = (
        gaussian_experiment("test.a", calls),
        gaussian_experiment("test.b", calls),
        gaussian_experiment("test.bad", calls, fail=True),
    )
    full = reproduce(None, tmp_path, seed=1, experiments=[a, b, bad])
    assert [e["status"] for e in full["experiments"]] == ["done", "done", "failed"]
    part = reproduce(None, tmp_path, seed=1, experiments=[a, b, bad], only=["test.b"])
    assert calls == ["test.a", "test.b", "test.bad"]  # nothing rerun: b was done
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["selected"] == ["test.b"] and [e["name"] for e in on_disk["experiments"]] == [
        "test.a",
        "test.b",
        "test.bad",
    ]
    kept_a, kept_b, kept_bad = part["experiments"]
    assert kept_a["status"] == "resumed" and kept_a["reason"] is None
    assert kept_a["result"] == full["experiments"][0]["result"]
    assert kept_b["status"] == "resumed"
    assert kept_bad["status"] == "failed" and "earlier run" in kept_bad["reason"]
    assert "deliberate failure" in kept_bad["reason"] and kept_bad["traceback"]
    html = (tmp_path / "report.html").read_text()
    assert "test.a" in html and "This run ran 1 of the 3 experiments" in html
    # with another seed, the kept result is marked as made with other parameters
    other = reproduce(None, tmp_path, seed=2, experiments=[a, b, bad], only=["test.b"])
    assert "seed differ" in other["experiments"][0]["reason"]


def test_only_in_a_fresh_folder_lists_the_others_as_not_run(tmp_path):
    a, b = gaussian_experiment("test.a"), gaussian_experiment("test.b")
    report = reproduce(None, tmp_path, experiments=[a, b], only=["test.a"])
    assert [e["status"] for e in report["experiments"]] == ["done", "pending"]
    assert "not selected in this run" in report["experiments"][1]["reason"]


def test_only_pattern_matching_nothing_is_refused(tmp_path):
    with pytest.raises(ParameterError, match="no experiment matches test.nope"):
        reproduce(
            None,
            tmp_path,
            experiments=[gaussian_experiment()],
            only=["test.nope"],
        )


def test_failed_in_run_counts_this_runs_failures_only(tmp_path):
    from learn2drive.report.runner import failed_in_run

    exps = [gaussian_experiment("test.a"), gaussian_experiment("test.bad", fail=True)]
    assert failed_in_run(reproduce(None, tmp_path, experiments=exps)) == ["test.bad"]
    assert failed_in_run(reproduce(None, tmp_path, experiments=exps, only=["test.a"])) == []


def test_a_full_disk_leaves_no_temporary_report(tmp_path, monkeypatch):
    import errno
    import pathlib

    real = pathlib.Path.write_text

    def full(self, text, *args, **kwargs):
        if self.name.startswith(".report.html."):
            real(self, text[: len(text) // 2], *args, **kwargs)  # half of it, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, text, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "write_text", full)
    with pytest.raises(OSError) as err:
        reproduce(None, tmp_path, experiments=[gaussian_experiment()])
    assert err.value.errno == errno.ENOSPC and err.value.filename == str(tmp_path / "report.html")
    assert sorted(p.name for p in tmp_path.rglob("*") if ".tmp" in p.name) == []
    assert not (tmp_path / "report.html").exists() and not (tmp_path / ".lock").exists()


_RACER = """
import os, random, sys, time
from pathlib import Path
from learn2drive.errors import ParameterError
from learn2drive.report.runner import OutputLock


def slow(call, most):  # widen the windows between file operations, where a takeover could race
    def wrapper(*args, **kwargs):
        time.sleep(random.uniform(0, most))
        return call(*args, **kwargs)
    return wrapper


os.open, os.unlink, os.stat = slow(os.open, 0.03), slow(os.unlink, 0.1), slow(os.stat, 0.1)
out, go, log = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
log.with_suffix(".ready").touch()
while not os.path.exists(go):  # all start together, once every racer has imported
    time.sleep(0.001)
try:
    with OutputLock(out):
        t0 = time.time()
        time.sleep(0.3)
        log.write_text(f"{t0} {time.time()}")
except ParameterError as exc:
    log.write_text("refused " + str(exc))
"""


@pytest.mark.parametrize("rounds, racers", [(1, 6), pytest.param(3, 10, marks=pytest.mark.slow)])
def test_runs_started_at_once_over_a_dead_runs_lock_never_both_proceed(tmp_path, rounds, racers):
    """Processes race for a folder whose lock a killed run left, with random delays before their
    file operations (the unlink-and-recreate takeover this replaced let 2 to 4 of them through at
    once in every such round)."""
    import os
    import subprocess
    import sys
    import time
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[2] / "src")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [src, os.environ.get("PYTHONPATH")])),
    }
    for r in range(rounds):
        out, go = tmp_path / f"out{r}", tmp_path / f"go{r}"
        out.mkdir()
        (out / ".lock").write_text("999999999")  # the pid of a killed run, long gone
        logs = [tmp_path / f"log{r}_{i}.txt" for i in range(racers)]
        procs = [
            subprocess.Popen([sys.executable, "-c", _RACER, str(out), str(go), str(log)], env=env)
            for log in logs
        ]
        deadline = time.monotonic() + 120
        while not all(log.with_suffix(".ready").exists() for log in logs):
            assert time.monotonic() < deadline and all(p.poll() is None for p in procs)
            time.sleep(0.01)
        go.touch()
        for p in procs:
            assert p.wait(timeout=60) == 0
        texts = [log.read_text() for log in logs]
        held = sorted(tuple(map(float, t.split())) for t in texts if not t.startswith("refused"))
        assert held, texts
        for (_, end), (begin, _) in zip(held, held[1:]):
            assert begin >= end, f"two runs held {out} at once: {held}"
        assert all(
            "is in use by another reproduce (pid " in t for t in texts if t.startswith("refused")
        )
        assert not (out / ".lock").exists()


def test_only_without_the_data_keeps_the_results_made_with_it(tmp_path):
    (tmp_path / "data" / "imu").mkdir(parents=True)
    real, sim = gaussian_experiment("test.real", needs=("imu",)), gaussian_experiment("test.sim")
    reproduce(tmp_path / "data", tmp_path / "out", experiments=[real, sim])
    report = reproduce(None, tmp_path / "out", experiments=[real, sim], only=["test.sim"])
    kept = report["experiments"][0]
    assert kept["status"] == "resumed" and kept["result"]["key"]["data"]
    assert "could not have made it" in kept["reason"] and "--data" in kept["reason"]


def test_a_figure_linked_out_of_its_folder_is_not_kept(tmp_path):
    calls = []
    exp = gaussian_experiment(calls=calls)
    reproduce(None, tmp_path / "out", experiments=[exp])
    png = tmp_path / "out" / "test.gauss" / "hist.png"
    (tmp_path / "elsewhere.png").write_bytes(png.read_bytes())
    png.unlink()
    png.symlink_to(tmp_path / "elsewhere.png")
    reproduce(None, tmp_path / "out", experiments=[exp])
    assert len(calls) == 2 and not png.is_symlink()


def test_a_lock_that_is_a_symbolic_link_is_not_followed(tmp_path):
    import errno

    from learn2drive.report.runner import OutputLock

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / ".lock").symlink_to(victim)
    with pytest.raises(OSError) as err:
        with OutputLock(tmp_path / "out"):
            pass
    assert err.value.errno == errno.ELOOP and victim.read_text() == "keep me"


def test_a_full_only_experiment_is_listed_not_run_under_quick(tmp_path):
    calls = []
    exp = dataclasses.replace(gaussian_experiment("test.full", calls), full_only=True)
    report = reproduce(None, tmp_path, quick=True, experiments=[exp])
    entry = report["experiments"][0]
    assert calls == [] and entry["status"] == "unsupported"
    assert "full setting only" in entry["reason"]
    report = reproduce(None, tmp_path, quick=False, experiments=[exp])
    assert calls == ["test.full"] and report["experiments"][0]["status"] == "done"
