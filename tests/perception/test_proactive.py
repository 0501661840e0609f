"""The proactive operating point (perception/proactive.py) on tiny synthetic roads, no bundle:
the cap slows before a known rough stretch to the planner's speed for the predicted shock, never
above the limit, and lifts once past it; the gain is chosen from the training events alone, as
the deepest slowing within the time budget."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from learn2drive.perception.proactive import (
    GAINS,
    arrival_cap,
    choose_gain,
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
    target = event_targets(predicted, LIMIT, planner.pair[0], planner.floor, 1.0)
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


def test_the_gain_is_the_deepest_slowing_within_the_budget_on_the_training_events():
    planner = VelocityPlanner.from_thesis_units(0.25, 1.0)
    ev = _events(starts=((150.0, 165.0), (400.0, 410.0)), length_m=2000.0)
    point = choose_gain(Classifier(), ev, lambda k, d: np.full(len(d), LIMIT), planner)
    assert [r["gain"] for r in point.table] == list(GAINS) and point.events == len(ev)
    times = np.array([r["time_change_pct"] for r in point.table])
    l4 = np.array([r["L4_change_pct"] for r in point.table])
    assert times[0] > point.budget_pct  # gain 1 would cost too much here
    first = int(np.flatnonzero(times <= point.budget_pct)[0])
    assert point.gain == GAINS[first] and l4[first] < -50 and not point.note
    assert np.all(np.diff(times) <= 1e-9)  # a larger gain slows less
    # nothing else decides: the same events give the same choice, a tighter budget a larger gain
    again = choose_gain(Classifier(), ev, lambda k, d: np.full(len(d), LIMIT), planner)
    assert again.gain == point.gain
    tight = choose_gain(
        Classifier(), ev, lambda k, d: np.full(len(d), LIMIT), planner, budget_pct=1.0
    )
    assert tight.gain > point.gain


def test_with_no_gain_within_the_budget_the_shallowest_is_taken_and_said():
    planner = VelocityPlanner.from_thesis_units(0.25, 1.0)
    ev = _events(starts=((0.0, 600.0),), rugged=50.0)  # rugged all the way: every gain slows
    point = choose_gain(
        Classifier(), ev, lambda k, d: np.full(len(d), LIMIT), planner, budget_pct=0.0
    )
    assert point.gain == max(GAINS) and "no gain within" in point.note


@pytest.mark.parametrize("limit", [3.0, 15.0])
def test_targets_never_exceed_the_limit_nor_fall_below_the_floor(limit):
    planner = VelocityPlanner.from_thesis_units(0.25, 1.0)
    predicted = np.array([0.0, 0.001, 0.5, 50.0])
    target = event_targets(predicted, limit, planner.pair[0], planner.floor, 1.0)
    assert (target <= limit).all()
    assert (target >= min(planner.floor, limit)).all() and target[0] == limit
