"""The terrain part's held-out tail keeps rugged and smooth events whenever the log has both: a
half-mile drive whose last 30 % holds no rugged event still learns a terrain part, in its first
``learn`` and in an update alike (synthetic events, so this runs in the default suite)."""

from __future__ import annotations

import numpy as np
import pytest

from learn2drive.perception.logs import Prepared
from learn2drive.perception.terrain import TerrainLearner, holdout_cut
from learn2drive.terrain.dataset import ARRAY_FIELDS
from tests.terrain.test_classifier import synthetic_events

pytestmark = pytest.mark.usefixtures("one_numba_thread")


def _rugged_none_after(name: str, seed: int, n: int, last_rugged: int) -> Prepared:
    """``n`` events in route order; none rugged after event ``last_rugged``, which is rugged."""
    data = synthetic_events(seed, n=n, n_points=12)
    data.ruggedness[last_rugged + 1 :] = 0.1
    data.ruggedness[last_rugged] = 1.0
    assert data.labels()[:last_rugged].sum() >= 2  # more rugged events before it
    return Prepared(
        {f: getattr(data, f) for f in ARRAY_FIELDS},
        {"log": name, "sha256": name, "meta": {"closest_laser": 0}},
    )


@pytest.mark.parametrize(
    "labels, nominal, cut",
    [
        ("0010100100", 7, 7),  # the tail [7:] holds both classes already
        ("0101000000", 7, 3),  # no rugged event in [7:]: the tail starts at the last one
        ("0000000101", 3, 8),  # the head [:3] has no rugged event: the tail shrinks to [8:]
        ("0000000011", 7, 7),  # no smooth event after the first rugged one: no cut can
        ("1000000000", 7, 7),  # one rugged event: no cut gives both sides both classes
        ("1100000000", 7, 7),  # both rugged events before every smooth one: none can
    ],
)
def test_the_cut_moves_as_little_as_it_must(labels, nominal, cut):
    got = holdout_cut(np.array([c == "1" for c in labels]), nominal)
    assert got == cut
    y = np.array([c == "1" for c in labels])
    if got != nominal:  # a moved cut gives both sides both classes
        assert y[:got].any() and not y[:got].all() and y[got:].any() and not y[got:].all()


def test_a_log_whose_last_30_percent_is_smooth_still_learns_terrain_with_both_classes_held_out():
    learner = TerrainLearner(restarts=1, sweeps=1)
    log = _rugged_none_after("a", 11, 60, last_rugged=35)
    learned = learner.learn_prepared([log])  # the nominal tail [42:] has no rugged event
    truth = learned.model.test.labels()
    assert truth.any() and not truth.all()
    assert (len(learned.model.train), len(learned.model.test)) == (35, 25)
    np.testing.assert_array_equal(learned.model.test.distance, np.arange(35, 60))
    assert learned.metrics["test_positives"] == 1 and learned.metrics["test_events"] == 25
    assert learned.metrics["learned_from"][0]["held_out_events"] == 25
    assert any("last 25 of 60 events held out (not 18)" in n for n in learned.notes)
    assert np.isfinite(learned.metrics["auroc"]["self-supervised"])


def test_an_update_with_such_a_log_scores_its_own_tail_as_the_first_learn_does():
    learner = TerrainLearner(restarts=1, sweeps=1)
    first = learner.learn_prepared([_rugged_none_after("a", 11, 60, last_rugged=50)])
    new = _rugged_none_after("b", 12, 50, last_rugged=30)
    alone = learner.learn_prepared([new])
    second = learner.update_prepared(first, [new])
    # the same tail of b as a first learn holds out, and the earlier tails are folded in
    np.testing.assert_array_equal(second.model.test.distance, alone.model.test.distance)
    assert len(second.model.test) == 20
    assert len(second.model.train) == 60 + 30
    assert "the new logs' tails" in second.notes[0]
    assert any("last 20 of 50 events held out (not 15)" in n for n in second.notes)
