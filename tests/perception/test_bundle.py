"""``learn2drive learn`` on real logs without a laser (speed only, the rest skipped by name), and
the bundle's safety: a replaced file loads nothing and is named, a newer format is refused saying
so."""

from __future__ import annotations

import hashlib
import json
import pickle
from pathlib import Path

import pytest

from learn2drive import savefile
from learn2drive.errors import DataFormatError
from learn2drive.perception import speed as speed_part
from learn2drive.perception.bundle import FORMAT_VERSION, MANIFEST, load_bundle
from learn2drive.perception.learn import learn, summary_path
from learn2drive.speed.learn import fit_to_human, loss
from tests.badinput.harness import assert_refused, error_lines, run

KITTI = ("2011_09_26_drive_0001_oxts", "2011_09_26_drive_0002_oxts")


@pytest.fixture
def kitti(shared_data) -> list[Path]:
    return [shared_data / "imu" / "kitti_oxts" / name for name in KITTI]


@pytest.fixture
def kitti_bundle(kitti, tmp_path) -> Path:
    learn(kitti[:1], out=tmp_path / "bundle")
    return tmp_path / "bundle"


def _manifest(folder: Path) -> dict:
    return json.loads((folder / MANIFEST).read_text())


def test_kitti_learns_speed_and_skips_the_rest_by_name(kitti, tmp_path):
    out = tmp_path / "bundle"
    outcome = run(["learn", *map(str, kitti), "--out", str(out)])
    assert outcome.code == 0, outcome.describe()
    doc = _manifest(out)
    assert doc["format"] == "learn2drive-bundle" and doc["format_version"] == FORMAT_VERSION
    assert set(doc["parts"]) == {"speed"}
    assert doc["skipped"]["terrain"].startswith("no laser stream; the log has imu (imu)")
    assert doc["skipped"]["camera"].startswith("no laser stream; the log has imu")
    assert doc["skipped"]["features"].startswith("no camera")
    assert [e["format"] for e in doc["logs"]] == ["kitti_raw", "kitti_raw"]
    assert all(len(e["sha256"]) == 64 for e in doc["logs"])
    speed = doc["parts"]["speed"]
    assert speed["params"]["alpha_g"] > 0 and speed["params"]["beta_mph_s"] > 0
    assert {"test_loss", "constant_test_loss", "limits_test_loss"} <= set(speed["metrics"])
    assert "no speed limits logged" in " ".join(speed["notes"])  # what stands in, said
    assert "terrain" in outcome.stdout and "no laser stream" in outcome.stdout
    summary = json.loads(summary_path(out).read_text())
    assert summary["format"] == "learn2drive.result" and summary["command"].startswith(
        "learn2drive learn"
    )
    bundle = load_bundle(out)
    planner = bundle.parts["speed"].model.planner
    assert planner.alpha_g == pytest.approx(speed["params"]["alpha_g"])
    assert len(bundle.parts["speed"].model.traces) == 2


def test_comma2k19_learns_speed_only(shared_data, tmp_path):
    seg = next((shared_data / "imu" / "comma2k19").glob("*/*/*/processed_log")).parent
    bundle = learn([seg], out=tmp_path / "b", parts=["speed", "terrain"])
    assert set(bundle.parts) == {"speed"}
    assert bundle.skipped == {"terrain": bundle.skipped["terrain"]}
    assert bundle.skipped["terrain"].startswith("no laser stream; the log has imu (imu), speed")


def test_phone_csv_needs_the_time_policy_and_learns_with_it(kitti, shared_data, tmp_path):
    csv = shared_data / "imu" / "potholes_pittsburgh" / "trip1_sensors.csv"
    outcome = run(["learn", str(csv), str(kitti[0]), "--out", str(tmp_path / "a")])
    assert outcome.code == 1, outcome.describe()  # the CSV failed, the KITTI drive learned
    failed = [ln for ln in outcome.stdout.splitlines() if ln.startswith("failed:")]
    assert len(failed) == 1 and str(csv) in failed[0] and "--time-policy" in failed[0]
    assert _manifest(tmp_path / "a")["failed"] and "speed" in _manifest(tmp_path / "a")["parts"]
    outcome = run(["learn", str(csv), "--time-policy", "spread", "--out", str(tmp_path / "b")])
    assert outcome.code == 0, outcome.describe()
    doc = _manifest(tmp_path / "b")
    assert set(doc["parts"]) == {"speed"} and doc["logs"][0]["format"] == "phone_csv"
    assert doc["skipped"]["terrain"].startswith("no laser stream")


def test_update_refits_on_every_trace_and_skips_a_log_seen(kitti, tmp_path):
    out = tmp_path / "bundle"
    first = learn(kitti[:1], out=out)
    second = learn(kitti[1:], out=out, update=out)
    old, new = second.parts["speed"].model.traces
    # the earlier log's trace learned whole, the new one's first half, scored on its second half
    fit = fit_to_human([new], learned=[old])
    assert second.parts["speed"].params["alpha_g"] == fit.alpha_g
    assert second.parts["speed"].metrics["test_loss"] == pytest.approx(fit.test_loss)
    tail = new.take(slice(new.cut(0.5), None))
    assert second.parts["speed"].metrics["previous_test_loss"] == pytest.approx(
        sum(loss([tail], first.parts["speed"].model.planner))
    )
    doc = _manifest(out)
    assert [e["log"] for e in doc["logs"]] == [str(k) for k in kitti]
    assert doc["parts"]["speed"]["metrics"]["learned_from"] == [
        {"log": e["log"], "sha256": e["sha256"], "tail_held_out": held}
        for e, held in zip(doc["logs"], (False, True))
    ]
    loaded = load_bundle(out).parts["speed"].model
    assert loaded.planner.alpha_g == pytest.approx(fit.alpha_g) and len(loaded.traces) == 2
    third = learn(kitti[:1], out=out, update=out)  # nothing new: kept, and said
    assert "kept as learned before" in " ".join(third.parts["speed"].notes)
    assert third.parts["speed"].params == second.parts["speed"].params


def test_a_format_1_bundle_loads_and_updates(kitti, kitti_bundle, tmp_path):
    """Format 1 (before the parts listed their logs) is still read, and an update of it folds its
    trace in whole like any earlier one."""
    traces = kitti_bundle / "speed" / "traces.npz"
    arrays, meta = savefile.read_npz(traces, savefile.SPEED_TRACES, speed_part._TRACE_MEMBERS)
    del meta["logs"]
    savefile.write_npz(traces, savefile.SPEED_TRACES, arrays, meta=meta, compressed=True)
    doc = _manifest(kitti_bundle)
    doc["format_version"] = 1
    del doc["parts"]["speed"]["metrics"]["learned_from"]
    entry = next(f for f in doc["parts"]["speed"]["files"] if f["name"] == "speed/traces.npz")
    entry["sha256"] = hashlib.sha256(traces.read_bytes()).hexdigest()
    (kitti_bundle / MANIFEST).write_text(json.dumps(doc))
    assert load_bundle(kitti_bundle).parts["speed"].model.logs == []
    second = learn(kitti[1:], out=tmp_path / "b2", update=kitti_bundle)
    assert second.manifest["format_version"] == FORMAT_VERSION
    first, new = second.parts["speed"].metrics["learned_from"]
    assert first["sha256"] is None and first["tail_held_out"] is False  # format 1 kept no digest
    assert new["sha256"] == second.logs[-1]["sha256"] and new["tail_held_out"] is True


class _Payload:
    """A pickle that would create ``marker`` when loaded: loading must never run it."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_pickle_in_place_of_an_array_file_loads_nothing(kitti_bundle, tmp_path):
    marker = tmp_path / "pwned"
    target = kitti_bundle / "speed" / "traces.npz"
    target.write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(DataFormatError) as err:
        load_bundle(kitti_bundle)
    assert str(target) in str(err.value) and "nothing was loaded" in str(err.value)
    # the manifest's digest rewritten to the pickle's: the file itself is refused, never unpickled
    doc = _manifest(kitti_bundle)
    entry = next(f for f in doc["parts"]["speed"]["files"] if f["name"] == "speed/traces.npz")
    entry["sha256"] = hashlib.sha256(target.read_bytes()).hexdigest()
    (kitti_bundle / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(DataFormatError) as err:
        load_bundle(kitti_bundle)
    assert str(target) in str(err.value) and "pickle" in str(err.value)
    outcome = run(
        ["learn", str(kitti_bundle), "--update", str(kitti_bundle), "--out", str(tmp_path / "x")]
    )
    assert_refused(outcome, target, says="pickle")
    assert not marker.exists() and not (tmp_path / "x").exists()


def test_a_newer_bundle_format_is_refused_saying_so(kitti_bundle):
    doc = _manifest(kitti_bundle)
    doc["format_version"] = FORMAT_VERSION + 1
    (kitti_bundle / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(DataFormatError, match="a newer learn2drive is needed") as err:
        load_bundle(kitti_bundle)
    assert str(kitti_bundle / MANIFEST) in str(err.value)


def test_a_file_outside_the_part_folder_is_refused(kitti_bundle):
    doc = _manifest(kitti_bundle)
    doc["parts"]["speed"]["files"][0]["name"] = "../../etc/passwd"
    (kitti_bundle / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(DataFormatError, match="outside speed/"):
        load_bundle(kitti_bundle)


def test_out_that_is_not_a_bundle_is_refused_before_any_work(kitti, tmp_path):
    other = tmp_path / "photos"
    other.mkdir()
    (other / "keep.jpg").write_bytes(b"x")
    outcome = run(["learn", str(kitti[0]), "--out", str(other)])
    assert outcome.code == 2 and "not a learn2drive bundle" in error_lines(outcome)[0]
    assert (other / "keep.jpg").read_bytes() == b"x"


def test_nothing_learned_leaves_no_folder_and_no_temporaries(tmp_path):
    outcome = run(["learn", str(tmp_path / "none.mcap"), "--out", str(tmp_path / "b")])
    assert outcome.code == 2 and "nothing learned" in error_lines(outcome)[0]
    assert "none.mcap" in error_lines(outcome)[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_learn_is_importable_from_the_package():
    import learn2drive
    from learn2drive import learn as top

    assert top is learn and learn2drive.learn is learn


def test_update_keeps_the_parts_it_was_not_asked_to_learn(kitti, kitti_bundle):
    before = _manifest(kitti_bundle)["parts"]["speed"]["params"]
    bundle = learn(kitti[1:], out=kitti_bundle, update=kitti_bundle, parts=["terrain"])
    assert bundle.manifest["parts"]["speed"]["params"] == before
    assert bundle.skipped["terrain"].startswith("no laser stream")
    assert load_bundle(kitti_bundle).parts["speed"].params == before


def test_a_setting_the_learner_does_not_take_is_refused(kitti, tmp_path):
    from learn2drive.errors import ParameterError

    with pytest.raises(ParameterError, match="speed: bad settings"):
        learn(kitti[:1], out=tmp_path / "b", settings={"speed": {"no_such": 1}})
    assert not (tmp_path / "b").exists()
