"""``learn2drive demo``: its steps in order (drive, learn, drive, run, closed loop, report), each
printed with its command and wall time, on a tiny drive with the report's registry replaced by one
fast experiment: the bundle, the annotated MCAP, the closed-loop result, the report and demo.json
are written."""

from __future__ import annotations

import json
import re

import pytest

import learn2drive.report.experiments  # noqa: F401  (fills the real registry before it is replaced)
from learn2drive.report import registry
from learn2drive.report.demo import loop_steps
from tests.badinput.harness import run
from tests.report.fakes import gaussian_experiment

#: Tiny drives: the speed part learns, the terrain part is skipped (too few rugged events).
TINY = ["--miles", "0.05", "--run-miles", "0.02"]


@pytest.fixture
def one_experiment(monkeypatch):
    exp = gaussian_experiment("test.a")
    monkeypatch.setattr(registry, "REGISTRY", {exp.name: exp})


@pytest.mark.slow  # about 20 s on a quiet machine: it compiles the simulator and learns
def test_the_demo_runs_the_loop_then_the_report(tmp_path, one_experiment):
    out = tmp_path / "demo"
    outcome = run(["demo", "--out", str(out), *TINY])
    assert outcome.code == 0 and outcome.escaped is None, outcome.describe()
    titles = [s.title for s in loop_steps(out)] + ["the quick report"]
    for k, title in enumerate(titles, 1):
        head = re.escape(f"[{k}/{len(titles)}] {title}: ")
        assert re.search(head + "learn2drive ", outcome.stdout), title  # the command before
        assert re.search(head + r"\d+\.\d s$", outcome.stdout, re.M), title  # its time after
    manifest = json.loads((out / "bundle" / "manifest.json").read_text())
    assert "speed" in manifest["parts"]
    assert (out / "annotated.mcap").stat().st_size > 0 and (out / "report.html").is_file()
    loop = json.loads((out / "closed_loop.json").read_text())
    assert loop["command"].startswith("learn2drive sim") and (out / "closed_loop.mcap").is_file()
    steps = json.loads((out / "demo.json").read_text())["steps"]
    assert [s["step"] for s in steps] == titles and all(s["wall_s"] > 0 for s in steps)
    assert "annotated.mcap" in outcome.stdout and "report.html" in outcome.stdout


def test_a_failing_step_stops_the_demo_naming_it(tmp_path, one_experiment):
    out = tmp_path / "demo"
    (out / "train.mcap").mkdir(parents=True)
    (out / "train.mcap" / "notes.txt").write_text("a folder of mine where the first drive goes")
    outcome = run(["demo", "--out", str(out), *TINY])
    assert outcome.code == 2, outcome.describe()
    assert "learn2drive demo: the step 'simulate a training drive' failed" in outcome.stderr
    assert "[1/6] " in outcome.stdout and "[2/6] " not in outcome.stdout
    assert (out / "train.mcap" / "notes.txt").is_file() and not (out / "report.html").exists()
