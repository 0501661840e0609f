"""The runner: resume by result.json, atomic results, failures and unsupported experiments reported."""

from __future__ import annotations

import io
import json

import pytest

from learn2drive.errors import ParameterError
from learn2drive.report.runner import Progress, reproduce
from tests.report.fakes import gaussian_experiment


def quiet():
    return Progress(io.StringIO())


def test_result_json_holds_parameters_seed_duration_machine(tmp_path):
    exp = gaussian_experiment()
    report = reproduce(None, tmp_path, seed=3, experiments=[exp], progress=quiet())
    result = json.loads((tmp_path / "test.gauss" / "result.json").read_text())
    assert {k: v for k, v in result["key"].items() if k != "code"} == {"params": {"size": 200}, "seed": 3,
                                                                       "quick": False, "data": {}}
    assert len(result["key"]["code"]) == 64
    assert result["duration_s"] >= 0
    assert result["machine"]["cpu_count"] >= 1 and result["machine"]["platform"]
    assert result["outcome"]["metrics"]["n"] == 200
    assert report["experiments"][0]["status"] == "done"
    # nothing but the finished files: the temporary files were renamed into place
    assert sorted(p.name for p in (tmp_path / "test.gauss").iterdir()) == ["hist.png", "result.json"]
    assert not list(tmp_path.glob(".*tmp"))


def test_rerun_skips_finished_and_gives_identical_results(tmp_path):
    calls = []
    exps = [gaussian_experiment("test.a", calls), gaussian_experiment("test.b", calls)]
    first = reproduce(None, tmp_path, seed=1, experiments=exps, progress=quiet())
    png = (tmp_path / "test.a" / "hist.png").read_bytes()
    second = reproduce(None, tmp_path, seed=1, experiments=exps, progress=quiet())
    assert calls == ["test.a", "test.b"]
    assert [e["status"] for e in second["experiments"]] == ["resumed", "resumed"]
    assert [e["result"] for e in first["experiments"]] == [e["result"] for e in second["experiments"]]
    assert (tmp_path / "test.a" / "hist.png").read_bytes() == png


def test_changed_seed_or_settings_redo_the_experiment(tmp_path):
    calls = []
    exp = gaussian_experiment("test.a", calls)
    reproduce(None, tmp_path, seed=1, experiments=[exp], progress=quiet())
    reproduce(None, tmp_path, seed=2, experiments=[exp], progress=quiet())
    report = reproduce(None, tmp_path, seed=2, quick=True, experiments=[exp], progress=quiet())
    assert calls == ["test.a"] * 3
    assert report["experiments"][0]["result"]["outcome"]["metrics"]["n"] == 50


def test_same_seed_same_numbers_in_a_fresh_folder(tmp_path):
    exp = gaussian_experiment()
    a = reproduce(None, tmp_path / "a", seed=5, experiments=[exp], progress=quiet())
    b = reproduce(None, tmp_path / "b", seed=5, experiments=[exp], progress=quiet())
    assert a["experiments"][0]["result"]["outcome"] == b["experiments"][0]["result"]["outcome"]
    assert (tmp_path / "a/test.gauss/hist.png").read_bytes() == (tmp_path / "b/test.gauss/hist.png").read_bytes()


def test_unreadable_result_is_redone(tmp_path):
    calls = []
    exp = gaussian_experiment("test.a", calls)
    reproduce(None, tmp_path, experiments=[exp], progress=quiet())
    (tmp_path / "test.a" / "result.json").write_text('{"key": ')  # cut short by a crash
    report = reproduce(None, tmp_path, experiments=[exp], progress=quiet())
    assert calls == ["test.a", "test.a"] and report["experiments"][0]["status"] == "done"


def test_failure_is_reported_not_saved_and_retried(tmp_path):
    calls = []
    exps = [gaussian_experiment("test.bad", calls, fail=True), gaussian_experiment("test.good", calls)]
    report = reproduce(None, tmp_path, experiments=exps, progress=quiet())
    bad, good = report["experiments"]
    assert bad["status"] == "failed" and "deliberate failure" in bad["reason"]
    assert good["status"] == "done"
    assert not (tmp_path / "test.bad" / "result.json").exists()
    reproduce(None, tmp_path, experiments=exps, progress=quiet())
    assert calls == ["test.bad", "test.good", "test.bad"]


def test_unsupported_experiments_carry_the_reason(tmp_path):
    (tmp_path / "data" / "imu").mkdir(parents=True)
    exps = [gaussian_experiment("test.needs_images", needs=("images/vehicles",)),
            gaussian_experiment("test.needs_imu", needs=("imu",)),
            gaussian_experiment("test.not_landed", modules=("learn2drive.no_such_part.experiments",)),
            gaussian_experiment("test.no_attr", modules=("learn2drive.report.runner:no_such_function",))]
    report = reproduce(tmp_path / "data", tmp_path / "out", experiments=exps, progress=quiet())
    by = {e["name"]: e for e in report["experiments"]}
    assert by["test.needs_images"]["status"] == "unsupported"
    assert "images/vehicles" in by["test.needs_images"]["reason"]
    assert by["test.needs_imu"]["status"] == "done"
    assert by["test.needs_imu"]["result"]["key"]["data"] == {"imu": str((tmp_path / "data" / "imu").resolve())}
    assert "not landed" in by["test.not_landed"]["reason"] and "no_such_part" in by["test.not_landed"]["reason"]
    assert "no_such_function" in by["test.no_attr"]["reason"]
    sim_only = reproduce(None, tmp_path / "out2", experiments=exps[:1], progress=quiet())
    assert "--data" in sim_only["experiments"][0]["reason"]


def test_progress_goes_to_the_stream(tmp_path):
    stream = io.StringIO()
    reproduce(None, tmp_path, experiments=[gaussian_experiment()], progress=Progress(stream))
    reproduce(None, tmp_path, experiments=[gaussian_experiment()], progress=Progress(stream))
    text = stream.getvalue()
    assert "[1/1] test.gauss: done in" in text and "[1/1] test.gauss: already done" in text


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_bad_seed_is_refused_before_work(tmp_path, seed):
    calls = []
    with pytest.raises(ParameterError):
        reproduce(None, tmp_path, seed=seed, experiments=[gaussian_experiment(calls=calls)], progress=quiet())
    assert calls == []


def test_missing_data_folder_is_refused(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        reproduce(tmp_path / "nope", tmp_path / "out", experiments=[gaussian_experiment()], progress=quiet())


def test_changed_code_is_rerun(tmp_path, monkeypatch):
    import learn2drive.report.runner as runner

    calls = []
    exp = gaussian_experiment("test.a", calls)
    reproduce(None, tmp_path, experiments=[exp], progress=quiet())
    reproduce(None, tmp_path, experiments=[exp], progress=quiet())
    monkeypatch.setattr(runner, "code_fingerprint", lambda e: "changed")
    reproduce(None, tmp_path, experiments=[exp], progress=quiet())
    assert calls == ["test.a", "test.a"]


def test_fingerprint_covers_the_part_packages():
    from learn2drive.report.runner import code_fingerprint

    plain = gaussian_experiment()
    with_part = gaussian_experiment(modules=("learn2drive.report.html",))
    assert code_fingerprint(plain) != code_fingerprint(with_part)
    assert code_fingerprint(with_part) == code_fingerprint(gaussian_experiment(modules=("learn2drive.report.html",)))


def test_stages_from_inside_an_experiment_are_shown_throttled(tmp_path):
    from learn2drive.report import Experiment, Outcome
    from learn2drive.report.runner import count_stage, fraction_stage, stage

    def run(data, out, seed, quick):
        for i in range(3):
            fraction_stage("simulating")(i / 2, "laser")
            count_stage("batches")(i + 1, 3)
        return Outcome(metrics={})

    stream = io.StringIO()
    stage("outside any run: ignored")
    reproduce(None, tmp_path, experiments=[Experiment("test.stages", "stages", "none", run)],
              progress=Progress(stream, heartbeat=3600))
    lines = [ln for ln in stream.getvalue().splitlines() if ln.startswith("    ... ")]
    assert lines == ["    ... simulating: laser 0 %"]  # the first, then nothing within the hour


def test_report_only_runs_nothing_and_marks_stale_results(tmp_path):
    calls = []
    a, b = gaussian_experiment("test.a", calls), gaussian_experiment("test.b", calls)
    reproduce(None, tmp_path, seed=1, experiments=[a], progress=quiet())
    report = reproduce(None, tmp_path, seed=2, experiments=[a, b], progress=quiet(), run=False)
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
            reproduce(None, tmp_path, experiments=[gaussian_experiment()], progress=quiet())
    (tmp_path / ".lock").write_text("999999999")  # left by a killed run: taken over
    assert reproduce(None, tmp_path, experiments=[gaussian_experiment()], progress=quiet())["experiments"]
    assert not (tmp_path / ".lock").exists()


def test_missing_figure_is_redone_or_reported(tmp_path):
    calls = []
    exp = gaussian_experiment(calls=calls)
    reproduce(None, tmp_path, experiments=[exp], progress=quiet())
    (tmp_path / "test.gauss" / "hist.png").unlink()
    reproduce(None, tmp_path, experiments=[exp], progress=quiet(), run=False)
    assert "figure hist.png is missing" in (tmp_path / "report.html").read_text()
    report = reproduce(None, tmp_path, experiments=[exp], progress=quiet())
    assert report["experiments"][0]["status"] == "done" and len(calls) == 2
    assert (tmp_path / "test.gauss" / "hist.png").is_file()
