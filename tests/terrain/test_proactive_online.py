"""Proactive speed control, online learning, the experiments' result objects and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_classifier import synthetic_events

from learn2drive.cli import main
from learn2drive.errors import ParameterError
from learn2drive.io import MPH, G
from learn2drive.shock import RoughnessMap
from learn2drive.speed import VelocityPlanner, replay
from learn2drive.terrain import RoughnessClassifier, TerrainDataset, thesis_scorer
from learn2drive.terrain import experiments as ex
from learn2drive.terrain.modelfile import load_model, save_model
from learn2drive.terrain.online import OnlineRoughnessLearner
from learn2drive.terrain.proactive import predicted_roughness, proactive_cap, replay_proactive

LIMIT = 20.0


def rough_road():
    """2 km at 20 m/s, smooth but for a rough stretch at 1000-1030 m."""
    position = np.arange(0.0, 2000.0, 0.2)
    rough = np.where((position >= 1000) & (position < 1030), 0.05 * G / MPH, 0.0005 * G / MPH)
    return RoughnessMap(position, rough, limit=np.full(len(position), LIMIT), source="test road")


def test_predicted_roughness_marks_event_windows():
    road = rough_road()
    here = predicted_roughness(road, [0.0, 1000.0, 1015.0], 15.0, [False, True, True])
    np.testing.assert_array_equal(here, (road.position >= 1000) & (road.position < 1030))


def test_cap_slows_before_the_patch_to_the_planners_speed():
    road = rough_road()
    here = (road.position >= 1000) & (road.position < 1030)
    planner = VelocityPlanner.preset("race")
    r = 0.05 * G / MPH
    cap = proactive_cap(road, here, planner, predicted_ruggedness=r)
    on = here
    np.testing.assert_allclose(cap[on][0], planner.alpha / r)  # eq. 2.2 with the predicted shock
    assert cap[road.position < 900].min() == LIMIT  # far before: the limit
    before = (road.position > 950) & (road.position < 1000)
    assert (np.diff(cap[before]) <= 1e-12).all() and cap[before][0] > cap[before][-1]
    # the replayed vehicle, capped, is already slow on arrival
    run = replay(road, planner, limit=np.minimum(road.limit, cap))
    assert run.speed[on][0] <= planner.alpha / r * 1.01


def test_proactive_cuts_shock_and_without_predictions_equals_reactive():
    road = rough_road()
    here = (road.position >= 1000) & (road.position < 1030)
    planner = VelocityPlanner.preset("race")
    reactive = replay(road, planner)
    pro = replay_proactive(road, planner, here, predicted_ruggedness=0.05 * G / MPH)
    assert pro.l4 < 0.5 * reactive.l4
    none = replay_proactive(
        road, planner, np.zeros(len(road), bool), predicted_ruggedness=0.05 * G / MPH
    )
    np.testing.assert_array_equal(none.speed, reactive.speed)
    with pytest.raises(ParameterError):
        proactive_cap(road, here, planner, predicted_ruggedness=0.0)


def test_tradeoff_experiment_normalises_by_the_limits_alone():
    road = rough_road()
    events = TerrainDataset.from_patches(
        [np.zeros((2, 6))] * 2, [np.zeros((2, 6))] * 2, [0.0, 1.0], distance=[0.0, 1000.0]
    )
    events.meta["event_length_m"] = 30.0
    res = ex.tradeoff_experiment(
        road, events, [False, True], predicted_ruggedness=0.05 * G / MPH, alphas_g=(0.1, 0.25, 1e6)
    )
    assert res.base_time_s == pytest.approx(2000.0 / LIMIT, rel=1e-3)
    assert res.reactive_time[-1] == pytest.approx(1.0) and res.reactive_shock[-1] == pytest.approx(
        1.0
    )
    assert (res.proactive_shock[:2] < res.reactive_shock[:2]).all()
    assert len(res.table()) == 3


def test_online_learner_updates_as_events_arrive():
    data = synthetic_events(5, n=400)
    learner = OnlineRoughnessLearner(
        RoughnessClassifier(random_state=0), first_sweeps=2, update_every=100
    )
    assert not learner.predict(data).any()  # nothing learned yet: nothing called rugged
    for part in np.array_split(np.arange(len(data)), 4):
        learner.partial_fit(data.take(part))
    assert learner.n_updates_ == 4 and learner.n_events_ == 400
    assert thesis_scorer()(learner.classifier, data, data.labels()) > 0.3
    np.testing.assert_array_equal(learner.predict(data), learner.classifier.predict(data))


def test_online_experiment_reports_score_by_miles():
    train = synthetic_events(6, n=300)
    train.distance[:] = np.linspace(0, 1.5 * 1609.344, len(train))
    res = ex.online_experiment(train, synthetic_events(7, n=200), batch_miles=0.5, update_every=50)
    assert len(res.miles) == 4 and (np.diff(res.miles) > 0).all()
    assert np.isfinite(res.auroc[-1]) and res.auroc[-1] > 0.6


def test_roc_experiment_on_synthetic_stretches():
    train, test = synthetic_events(8), synthetic_events(9)
    train.meta["closest_laser"] = test.meta["closest_laser"] = 0
    models = ex.fit_models(train, n_sweeps=2, threshold=0.5)
    res = ex.roc_experiment(models, train, test, threshold=0.5)
    assert set(res.auroc) == {
        "self-supervised",
        "z-difference, all lasers",
        "z-difference, closest laser",
    }
    assert res.auroc["self-supervised"] > res.auroc["z-difference, all lasers"]
    for fpr, tpr in res.curves.values():
        assert fpr[0] == 0 and fpr[-1] == 1 and (np.diff(tpr) >= 0).all()


def test_z_drift_recovers_a_linear_drift():
    rng = np.random.default_rng(0)
    patches = []
    for _ in range(50):
        p = np.zeros((40, 6))
        p[:, 0] = np.repeat(np.arange(20) * 0.01, 2)  # pairs at the same x-y
        p[:, 3] = rng.uniform(0, 2, 40)
        p[:, 2] = 0.03 * p[:, 3]  # 3 cm/s drift: |dz| = 0.03 |dtau|
        patches.append(p)
    data = TerrainDataset.from_patches(patches, patches, np.zeros(50))
    res = ex.z_drift(data, max_dxy=0.005, smooth_quantile=1.0)
    assert res.slope == pytest.approx(0.03, rel=0.05)


def test_model_json_round_trip(tmp_path):
    data = synthetic_events(10, n=120)
    model = RoughnessClassifier(n_sweeps=1).fit(data)
    save_model(model, tmp_path / "m.json")
    back = load_model(tmp_path / "m.json")
    np.testing.assert_array_equal(back.decision_function(data), model.decision_function(data))
    assert back.mu_ == model.mu_


def test_cli_fit_and_score(tmp_path, capsys):
    synthetic_events(11, n=150).save(tmp_path / "train.npz")
    synthetic_events(12, n=150).save(tmp_path / "test.npz")
    assert (
        main(
            [
                "terrain",
                "fit",
                str(tmp_path / "train.npz"),
                "--threshold",
                str(0.5 * MPH / G),
                "--sweeps",
                "1",
                "--out",
                str(tmp_path / "m.json"),
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / "m.json").read_text())["class"] == "RoughnessClassifier"
    assert (
        main(
            [
                "terrain",
                "score",
                str(tmp_path / "m.json"),
                str(tmp_path / "test.npz"),
                "--json",
                "--threshold",
                str(0.5 * MPH / G),
            ]
        )
        == 0
    )
    row = json.loads(capsys.readouterr().out)
    assert row["events"] == 150 and 0.5 < row["auroc"] <= 1.0


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    (tmp_path / "bad.npz").write_text("nope")
    assert (
        main(["terrain", "fit", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "m.json")]) == 2
    )
    assert "not a terrain dataset" in capsys.readouterr().err


@pytest.mark.slow  # two simulated drives; the option's checks and help run in tests/cli
def test_cli_label_at_a_coarser_laser_resolution(tmp_path, capsys):
    """``--laser-resolution 1``: half the beams, about half the points per patch, recorded in the
    meta."""
    sizes = {}
    for res in ("0.5", "1"):
        out = tmp_path / res
        assert (
            main(
                [
                    "terrain",
                    "label",
                    "--sim",
                    "desert",
                    "--miles",
                    "0.05",
                    "--seed",
                    "3",
                    "--lasers",
                    "2",
                    "--laser-resolution",
                    res,
                    "--radius",
                    "0.3",
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        data = TerrainDataset.load(
            next(p for p in out.glob("*.npz") if not p.stem.endswith("-road"))
        )
        assert data.meta["laser_resolution_deg"] == float(res) and len(data.meta["lasers"]) == 2
        sizes[res] = data.n_points / len(data)
    assert 0.4 < sizes["1"] / sizes["0.5"] < 0.6
    assert (
        main(
            [
                "terrain",
                "label",
                "--sim",
                "desert",
                "--miles",
                "0.05",
                "--laser-resolution",
                "0.7",
                "--out",
                str(tmp_path / "bad"),
            ]
        )
        == 2
    )
    assert "resolution" in capsys.readouterr().err
