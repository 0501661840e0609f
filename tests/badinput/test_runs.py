"""reproduce / demo on failing experiments, partial runs, damaged reports and a full disk: the exit
status says what happened, nothing is lost, nothing half-written stays behind."""

from __future__ import annotations

import errno
import json
import pathlib

import pytest

import learn2drive.report.experiments  # noqa: F401  (fills the real registry before it is replaced)
from learn2drive.report import registry
from learn2drive.report.readme import END, START, table_experiments
from tests.badinput.harness import assert_refused, garbage, run, truncations
from tests.report.fakes import gaussian_experiment


@pytest.fixture
def fake_registry(monkeypatch):
    """The registry replaced by two good experiments and one that raises."""
    exps = [
        gaussian_experiment("test.a"),
        gaussian_experiment("test.bad", fail=True),
        gaussian_experiment("test.b"),
    ]
    monkeypatch.setattr(registry, "REGISTRY", {e.name: e for e in exps})
    return exps


def _last(stderr: str) -> str:
    return stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("command", [["reproduce"], ["demo", "--report-only"]])
def test_a_failed_experiment_exits_1_naming_it(tmp_path, fake_registry, command):
    out = tmp_path / "out"
    outcome = run([*command, "--out", out])
    assert outcome.escaped is None, outcome.describe()
    assert outcome.code == 1, outcome.describe()
    last = _last(outcome.stderr)
    assert last.startswith(f"learn2drive {command[0]}: 1 experiment(s) failed: test.bad"), (
        outcome.describe()
    )
    assert str(out / "report.html") in last and "Traceback" not in outcome.stderr
    report = json.loads((out / "report.json").read_text())
    assert [e["status"] for e in report["experiments"]] == ["done", "failed", "done"]


def test_no_failure_exits_0(tmp_path, fake_registry):
    outcome = run(["reproduce", "--out", tmp_path, "--only", "test.a", "test.b"])
    assert outcome.code == 0 and "failed" not in _last(outcome.stderr), outcome.describe()


def test_an_earlier_failure_kept_by_a_partial_run_is_not_this_runs(tmp_path, fake_registry):
    assert run(["reproduce", "--out", tmp_path]).code == 1
    outcome = run(["reproduce", "--out", tmp_path, "--only", "test.a"])
    assert outcome.code == 0, outcome.describe()
    report = json.loads((tmp_path / "report.json").read_text())
    statuses = {e["name"]: e["status"] for e in report["experiments"]}
    assert statuses == {"test.a": "resumed", "test.bad": "failed", "test.b": "resumed"}


def _readme_rows(readme: pathlib.Path) -> list[str]:
    return table_experiments(readme.read_text().split(START)[1].split(END)[0])


def test_only_with_update_readme_keeps_every_row(tmp_path, fake_registry):
    out, readme = tmp_path / "out", tmp_path / "README.md"
    readme.write_text("# project\n")
    assert run(["reproduce", "--out", out, "--update-readme", readme]).code == 1  # test.bad fails
    rows = _readme_rows(readme)
    assert rows == ["test.a", "test.b"]
    outcome = run(["reproduce", "--out", out, "--only", "test.b", "--update-readme", readme])
    assert outcome.code == 0, outcome.describe()
    assert _readme_rows(readme) == rows
    assert json.loads((out / "report.json").read_text())["selected"] == ["test.b"]


def test_update_readme_from_a_report_lacking_its_rows_is_refused(tmp_path, fake_registry):
    readme = tmp_path / "README.md"
    readme.write_text("# project\n")
    run(
        [
            "reproduce",
            "--out",
            tmp_path / "full",
            "--only",
            "test.a",
            "test.b",
            "--update-readme",
            readme,
        ]
    )
    before = readme.read_text()
    outcome = run(
        ["reproduce", "--out", tmp_path / "fresh", "--only", "test.b", "--update-readme", readme]
    )
    line = assert_refused(outcome, readme, says="would be dropped")
    assert "test.a" in line and readme.read_text() == before
    assert (
        tmp_path / "fresh" / "report.json"
    ).exists()  # the run's own results are kept all the same
    # the same from an existing report (--readme-only)
    outcome = run(
        ["reproduce", "--out", tmp_path / "fresh", "--update-readme", readme, "--readme-only"]
    )
    assert_refused(outcome, readme, says="would be dropped")
    assert readme.read_text() == before


def _damaged_reports(good: bytes) -> dict[str, bytes]:
    report = json.loads(good)
    cases = {name: data for name, data in truncations(good).items()}
    cases["garbage"] = garbage(2048)
    cases["a_list"] = b"[1, 2]"
    cases["entries_not_a_list"] = json.dumps({**report, "experiments": {"a": 1}}).encode()
    cases["entry_not_an_object"] = json.dumps({**report, "experiments": [3]}).encode()
    entry = report["experiments"][0]
    cases["result_without_outcome"] = json.dumps(
        {**report, "experiments": [{**entry, "result": {"key": {}}}]}
    ).encode()
    cases["no_seed"] = json.dumps({k: v for k, v in report.items() if k != "seed"}).encode()
    return cases


def test_damaged_report_given_to_readme_only_is_refused(tmp_path, fake_registry):
    out, readme = tmp_path / "out", tmp_path / "README.md"
    run(["reproduce", "--out", out, "--only", "test.a"])
    good = (out / "report.json").read_bytes()
    readme.write_text("# project\n")
    for name, data in _damaged_reports(good).items():
        (out / "report.json").write_bytes(data)
        outcome = run(["reproduce", "--out", out, "--update-readme", readme, "--readme-only"])
        assert_refused(outcome, out / "report.json")
        assert readme.read_text() == "# project\n", name


def test_a_full_disk_is_one_line_naming_the_report_and_leaves_no_temporary(
    tmp_path, fake_registry, monkeypatch
):
    real = pathlib.Path.write_text

    def full(self, text, *args, **kwargs):
        if self.name.startswith(".report.html."):
            real(self, text[:100], *args, **kwargs)
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, text, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "write_text", full)
    outcome = run(["reproduce", "--out", tmp_path, "--only", "test.a"])
    assert_refused(outcome, tmp_path / "report.html", says="No space left on device")
    assert [p for p in tmp_path.rglob("*") if ".tmp" in p.name] == []
