"""The proactive operating point (perception/proactive.py) on tiny synthetic roads, no bundle:
the cap slows before a known rough stretch to the planner's speed for the predicted shock, never
above the limit, and lifts once past it; the gain is chosen from the training events alone, as
the deepest slowing within the time budget."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from learn2drive.perception.proactive import (
    arrival_cap,
    choose_threshold,
    event_targets,
    ruggedness_by_score,
)
from learn2drive.shock import RoughnessMap
from learn2drive.speed import Vehicle, VelocityPlanner, replay

LIMIT = 15.0  # m/s
ROUGH = (150.0, 165.0)  # m


@dataclasses.dataclass
class Events:
    """What the choice reads of a TerrainDataset: each event's route position and felt
    ruggedness (1/s), and (for the stand-in classifier below) its score."""

    distance: np.ndarray
    ruggedness: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return len(self.distance)


class Classifier:
    """Scores an event by the score it carries."""

    def decision_function(self, events: Events) -> np.ndarray:
        return events.score


def _events(starts=(ROUGH,), length_m: float = 600.0, rugged: float = 0.5) -> Events:
    d = np.arange(0.0, length_m, 1.5)
    rough = np.zeros(len(d), bool)
    for lo, hi in starts:
        rough |= (d >= lo) & (d < hi)
    rug = np.where(rough, rugged, 0.005)  # 1/s: rugged, and smooth road
    return Events(d, rug, np.where(rough, 10.0, -3.0))


def test_the_cap_slows_before_a_known_rough_stretch_and_lifts_once_past_it():
    ev = _events()
    planner = VelocityPlanner.from_thesis_units(0.25, 1.0)
    knots = ruggedness_by_score(Classifier(), ev)
    predicted = np.interp(ev.score, *knots)
    target = event_targets(predicted, LIMIT, planner.pair[0], planner.floor)
    rough = (ev.distance >= ROUGH[0]) & (ev.distance < ROUGH[1])
    assert np.allclose(target[rough], planner.pair[0] / 0.5) and (target[~rough] == LIMIT).all()
    decel = Vehicle().down / Vehicle().step_s
    cap = arrival_cap(ev.distance, target, decel)
    road = RoughnessMap(ev.distance, ev.ruggedness, limit=np.full(len(ev), LIMIT))
    run = replay(road, None, limit=np.minimum(LIMIT, cap))
    at = lambda x: run.speed[np.searchsorted(ev.distance, x)]  # noqa: E731
    assert (run.speed <= LIMIT).all() and (cap[ev.distance < 100] == LIMIT).all()
    assert at(ROUGH[0] - 12) < LIMIT - 2  # slowing before the stretch, braking as the car can
    on = run.speed[
        rough
    ]  # at the planner's speed on it (the replay's 1.5 m steps: first ~0.5 over)
    assert on[0] < 1.15 * target[rough][0] and (on[1:] <= target[rough][1:] + 1e-9).all()
    assert at(ROUGH[1] + 3) > at(ROUGH[1]) and (cap[ev.distance >= ROUGH[1]] == LIMIT).all()
    base = replay(road, None)
    assert run.l4 < 0.1 * base.l4 and run.completion_time > base.completion_time


#: A few of the candidates (the defaults' 276 pairs cost seconds on a loaded machine).
GAINS_HERE, FLAGGED_HERE = (1.0, 2.0, 4.0, 8.0), (0.3, 0.05, 0.005)


def _choose(ev, **kw):
    planner = VelocityPlanner.from_thesis_units(0.25, 1.0)
    limits = lambda k, d: np.full(len(d), LIMIT)  # noqa: E731
    kw = {"gains": GAINS_HERE, "flagged": FLAGGED_HERE, **kw}
    return choose_threshold(Classifier(), ev, limits, planner, **kw)


def test_the_pair_cuts_l4_most_within_the_budget_on_the_training_events():
    # three rugged stretches, the third scored like the false alarms (smooth events scoring
    # between smooth road and rugged ground)
    ev = _events(starts=((150.0, 165.0), (400.0, 410.0), (3000.0, 3030.0)), length_m=6000.0)
    alarms = np.arange(0, len(ev), 9)
    ev.score[alarms] = np.where(ev.ruggedness[alarms] > 0.1, ev.score[alarms], 4.0)
    ev.score[(ev.distance >= 3000.0) & (ev.distance < 3030.0)] = 4.0
    point = _choose(ev)
    assert point.name == "threshold" and point.events == len(ev) and not point.note
    assert [r["gain"] for r in point.table] == list(GAINS_HERE)  # each gain's best threshold
    assert {r["flagged_pct"] for r in point.table} <= {100 * f for f in FLAGGED_HERE}
    within = [r for r in point.table if r["time_change_pct"] <= point.budget_pct]
    best = min(within, key=lambda r: (r["L4_change_pct"], r["time_change_pct"]))
    assert (point.value, point.gain) == (best["threshold"], best["gain"])
    assert best["L4_change_pct"] < -40
    # nothing else decides: the same events give the same choice, a tighter budget cuts less
    again = _choose(ev)
    assert (again.value, again.gain) == (point.value, point.gain)
    tight = _choose(ev, budget_pct=1.0)
    chosen = [r for r in tight.table if (r["threshold"], r["gain"]) == (tight.value, tight.gain)]
    assert (
        chosen[0]["time_change_pct"] <= 1.0 and chosen[0]["L4_change_pct"] > best["L4_change_pct"]
    )


def test_with_nothing_within_the_budget_the_least_slowing_is_taken_and_said():
    ev = _events(starts=((0.0, 600.0),), rugged=50.0)  # rugged all the way: every one slows
    point = _choose(ev, budget_pct=0.0)
    assert point.gain == max(GAINS_HERE) and "nothing within" in point.note


@pytest.mark.parametrize("limit", [3.0, 15.0])
def test_targets_never_exceed_the_limit_nor_fall_below_the_floor(limit):
    planner = VelocityPlanner.from_thesis_units(0.25, 1.0)
    predicted = np.array([0.0, 0.001, 0.5, 50.0])
    target = event_targets(predicted, limit, planner.pair[0], planner.floor)
    assert (target <= limit).all()
    assert (target >= min(planner.floor, limit)).all() and target[0] == limit


class PointCounter:
    """Scores an event by the points its patches hold (left x 1000 + right), newest tau x 1e-6:
    what :func:`scores_by_lead` kept is then readable from the score."""

    def decision_function(self, events) -> np.ndarray:
        n = np.diff(events.offsets)
        newest = [
            events.points[a:b, 3].max() for a, b in zip(events.offsets[:-1], events.offsets[1:])
        ]
        return 1000.0 * n[0::2] + n[1::2] + 1e-6 * np.asarray(newest)[0::2]


def _seen_from_afar():
    """Two events 30 m apart on a car at 10 m/s; each patch saw one point at every whole metre of
    lead from 25 m down to 0 (tau = the time the car was that far before the event)."""
    from learn2drive.terrain.dataset import TerrainDataset

    distance = np.array([100.0, 130.0])
    t = distance / 10.0  # the car passes each event at these times
    leads = np.arange(25.0, -0.5, -1.0)
    patches = []
    for d in distance:
        tau = (d - leads) / 10.0
        pts = np.zeros((len(leads), 6))
        pts[:, 3] = tau
        patches.append(pts)
    return TerrainDataset.from_patches(
        patches, [p.copy() for p in patches], np.zeros(2), t=t, distance=distance, speed=[10.0] * 2
    )


def test_scores_by_lead_keep_only_the_points_seen_that_far_before_each_event():
    from learn2drive.perception.proactive import scores_by_lead

    ev = _seen_from_afar()
    leads = (30.0, 24.5, 20.0, 10.0, 0.0)
    known = scores_by_lead(PointCounter(), ev, leads, max_patch_points=100)
    # at 30 m nothing was seen; at 24.5 m one point a patch (too few: NaN); at 20 m the points of
    # leads 25..20 (6 a patch); at 0 m all 26
    assert np.isnan(known[:, :2]).all()
    assert np.allclose(np.floor(known[:, 2:] / 1000.0), [[6, 16, 26], [6, 16, 26]])
    assert np.allclose(known[:, 2:] % 1000.0 // 1.0, [[6, 16, 26], [6, 16, 26]])
    assert np.allclose(known[:, -1], PointCounter().decision_function(ev))


def test_scores_by_lead_keep_each_patch_newest_points_as_run_does():
    from learn2drive.perception.proactive import scores_by_lead

    ev = _seen_from_afar()
    known = scores_by_lead(PointCounter(), ev, (10.0, 0.0), max_patch_points=5)
    assert (np.floor(known / 1000.0) == 5).all()
    newest = 1e6 * (known % 1.0)  # the newest point kept: the car 10 m and 0 m before the event
    assert np.allclose(newest[:, 0], (ev.distance - 10.0) / 10.0, atol=1e-3)
    assert np.allclose(newest[:, 1], ev.distance / 10.0, atol=1e-3)


def test_causal_cap_slows_only_from_where_the_event_is_known_to_be_rough():
    from learn2drive.perception.proactive import causal_cap

    position = np.arange(0.0, 200.0, 1.0)
    rough_at = 150
    leads = (30.0, 20.0, 10.0, 0.0)
    known = np.full((len(position), len(leads)), -1.0)
    known[rough_at] = [np.nan, -1.0, 5.0, 5.0]  # first seen at 20 m, known rough from 10 m
    knots = (np.array([0.0, 5.0]), np.array([0.0, 2.0]))  # score 5 predicts ruggedness 2 (1/s)
    limit = np.full(len(position), 15.0)
    alpha, decel, radius = 8.0, 4.0, 0.3
    cap = causal_cap(position, known, leads, 1.0, knots, limit, alpha, 1.0, decel, radius)
    lead = position[rough_at] - position
    target = alpha / 2.0
    assert np.isinf(cap[lead > 11]).all()  # not yet known rough (one reading early: 11 m)
    within = (lead >= 0) & (lead <= 9)
    expect = np.sqrt(target**2 + 2 * decel * np.maximum(lead[within] - radius, 0.0))
    assert np.allclose(cap[within], np.minimum(expect, np.r_[expect[1:], expect[-1]]))
    assert np.isinf(cap[position > position[rough_at]]).all()  # lifted once past
    # known from everywhere, the cap is the arrival cap up to the leads' reach
    known[rough_at] = 5.0
    everywhere = causal_cap(position, known, leads, 1.0, knots, limit, alpha, 1.0, decel, 0.0)
    target_all = np.where(np.arange(len(position)) == rough_at, target, np.inf)
    arrival = arrival_cap(position, target_all, decel)
    near = (lead >= 0) & (lead <= 29)
    assert np.allclose(everywhere[near], arrival[near])
