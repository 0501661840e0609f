"""The registry: every experiment names its thesis counterpart, data and parameters; data it lacks
makes it unsupported with a reason; the command line lists and selects them."""

from __future__ import annotations

import json
import re

import pytest

from learn2drive.cli import main
from learn2drive.errors import ParameterError
from learn2drive.report.experiments import select
from learn2drive.report.registry import DRIVE, REGISTRY


def test_every_experiment_is_well_formed():
    exps = select(None)
    assert len(exps) == len(REGISTRY) >= 10
    parts = {"sim", "shock", "speed", "terrain", "features", "camera"}
    for exp in exps:
        assert re.fullmatch(r"[a-z]+\.[a-z0-9_]+", exp.name) and exp.part in parts, exp.name
        assert exp.thesis and exp.title and callable(exp.run)
        for quick in (True, False):
            json.dumps(exp.params(quick), allow_nan=False)
        for key, ref in exp.references.items():
            assert isinstance(ref.value, (int, float, str)) and ref.where, (exp.name, key)
            assert not isinstance(ref.value, str) or ref.value.strip(), (exp.name, key)


def test_thesis_counterparts_cover_every_part():
    thesis = " ".join(e.thesis for e in select(None))
    for fig in (
        "2.2",
        "2.3",
        "2.7",
        "3.5",
        "3.6",
        "4.4",
        "4.9",
        "Table 4.1",
        "Table 5.1",
        "5.7",
        "5.9",
    ):
        assert fig in thesis, fig


def test_without_data_only_simulator_experiments_are_supported():
    for exp in select(None):
        reason = exp.missing_data(None)
        if exp.needs:
            assert reason and "--data" in reason, exp.name
        else:
            assert reason is None, exp.name


def test_shared_layout_and_single_log(tmp_path, shared_data):
    needs_folders = [e for e in select(None) if e.needs and DRIVE not in e.needs]
    assert all(e.missing_data(shared_data) is None for e in needs_folders)
    log_only = [e for e in select(None) if DRIVE in e.needs]
    assert log_only and all("one log" in e.missing_data(shared_data) for e in log_only)
    kitti_drive = next((shared_data / "imu" / "kitti_oxts").glob("*_oxts"))
    assert all(e.missing_data(kitti_drive) is None for e in log_only)
    assert "images/vehicles/train" in select(["camera.table5_1"])[0].missing_data(tmp_path)


def test_select_by_glob_and_unknown_pattern():
    assert {e.name for e in select(["speed.fig2_7*", "sim.*"])} == {
        "speed.fig2_7_tradeoff",
        "sim.route",
    }
    with pytest.raises(ParameterError, match="no experiment matches nope"):
        select(["nope"])


def test_cli_list(capsys):
    assert main(["reproduce", "--list", "--only", "camera.*"]) == 0
    out = capsys.readouterr().out
    assert "camera.table5_1" in out and "Table 5.1" in out and "sim.route" not in out


def test_cli_readme_only_needs_a_report(tmp_path, capsys):
    (tmp_path / "README.md").write_text("# x\n")
    code = main(
        [
            "reproduce",
            "--out",
            str(tmp_path / "none"),
            "--update-readme",
            str(tmp_path / "README.md"),
            "--readme-only",
        ]
    )
    assert code == 2 and "report.json" in capsys.readouterr().err
