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
