"""``learn --update`` learns from every log seen: the terrain part's refit trains on the earlier
logs' events, their held-out tails included, is scored on the new log's tail, and the bundle an
update writes loads with the same model (synthetic events, so this runs in the default suite)."""

from __future__ import annotations

import numpy as np
import pytest

from learn2drive.perception.bundle import FORMAT_VERSION, load_bundle, write_parts
from learn2drive.perception.logs import Prepared
from learn2drive.perception.terrain import TerrainLearner
from learn2drive.terrain.dataset import ARRAY_FIELDS
from tests.terrain.test_classifier import synthetic_events

pytestmark = pytest.mark.usefixtures("one_numba_thread")


def _log(name: str, seed: int, n: int) -> Prepared:
    data = synthetic_events(seed, n=n, n_points=12)
    return Prepared({f: getattr(data, f) for f in ARRAY_FIELDS}, _meta(name))


def _meta(name: str) -> dict:
    """What ``learn`` gives a part with a log's arrays: its name, digest and the labeller's meta."""
    return {"log": name, "sha256": name * 4, "meta": {"closest_laser": 0}}


def test_an_update_trains_on_the_earlier_logs_whole_and_scores_the_new_tail(tmp_path):
    a, b = _log("a", 11, 60), _log("b", 12, 50)
    learner = TerrainLearner(restarts=1, sweeps=1)
    first = learner.learn_prepared([a])
    assert (len(first.model.train), len(first.model.test)) == (42, 18)
    second = learner.update_prepared(first, [b])
    # all 60 events of a (its 18 held out before folded in) and the first 35 of b; b's 15 held out
    assert (len(second.model.train), len(second.model.test)) == (95, 15)
    np.testing.assert_array_equal(
        second.model.train.distance, np.r_[np.arange(42), np.arange(42, 60), np.arange(35)]
    )
    np.testing.assert_array_equal(second.model.test.distance, np.arange(35, 50))
    assert second.metrics["train_events"] == 95 and second.metrics["test_events"] == 15
    assert second.metrics["previous_auroc_on_this_test"] is not None
    assert second.metrics["learned_from"] == [
        {"log": "a", "sha256": "aaaa", "events": 60, "held_out_events": 0},
        {"log": "b", "sha256": "bbbb", "events": 50, "held_out_events": 15},
    ]
    assert "18 of them held out until now" in second.notes[0]
    assert "of the warm-started and the from-scratch search" in second.notes[0]

    # the bundle the update writes loads, format 2, with the same events and classifier
    bundle = write_parts(
        tmp_path, {"terrain": (learner, second)}, logs=[], skipped={}, failed={}, settings={}
    )
    assert bundle.manifest["format_version"] == FORMAT_VERSION == 2
    loaded = load_bundle(tmp_path).parts["terrain"]
    assert len(loaded.model.train) == 95 and len(loaded.model.test) == 15
    np.testing.assert_array_equal(loaded.model.train.points, second.model.train.points)
    clf, back = (m.model.models["self-supervised"] for m in (second, loaded))
    np.testing.assert_array_equal(
        back.decision_function(second.model.test), clf.decision_function(second.model.test)
    )
    assert loaded.metrics["learned_from"] == second.metrics["learned_from"]


def test_a_new_tail_without_both_classes_keeps_the_earlier_tails_held_out():
    a = _log("a", 11, 60)
    smooth = synthetic_events(13, n=40, n_points=12)
    smooth.ruggedness[:] = 0.1  # no rugged event: the new tail alone cannot be scored
    b = Prepared({f: getattr(smooth, f) for f in ARRAY_FIELDS}, _meta("b"))
    learner = TerrainLearner(restarts=1, sweeps=1)
    second = learner.update_prepared(learner.learn_prepared([a]), [b])
    assert (len(second.model.train), len(second.model.test)) == (42 + 28, 18 + 12)
    assert second.metrics["learned_from"][0]["held_out_events"] == 18
    assert "the new tails alone lack a class" in second.notes[0]
