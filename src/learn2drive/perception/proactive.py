"""Where and how far the proactive command slows (thesis 3.8.2), chosen on the training drive.

Before an event the terrain classifier scores above a threshold, the proactive command caps the
speed so that the car arrives at ``gain x alpha / r`` (floored as the planner is): at gain 1 the
speed the learned planner would hold for the shock predicted there, ``r`` the ruggedness (shock /
speed, 1/s) the event's score predicts, learned from the training drive's held-out events (an
isotonic, increasing fit of felt ruggedness on the score: :func:`ruggedness_by_score`). Past the
event the cap lifts at once (the car re-accelerates as fast as its controller allows). The
threshold gates the trigger: the learned alpha is often below what smooth road gives at the limit
(the planner would slow everywhere), so only the events the classifier singles out slow the car.

The operating choice, the threshold and the gain, is made on the training drive only
(:func:`choose_threshold`): the held-out events, in driving order, are replayed
(:func:`learn2drive.speed.replay`, the thesis's method) with speed limits alone and under the cap
for every candidate pair (thresholds: the scores above which a fraction :data:`FLAGGED` of the
held-out events lie; gains :data:`GAINS`); the pair cutting L4 most with a completion time within
:data:`TIME_BUDGET_PCT` of limits alone is chosen. Each event slows the replayed car as ``run`` can:
from the score known at each distance before it (:func:`scores_by_lead`: only the points seen by
then, the lasers reaching ~20 m ahead), not from its final score at any distance.
:func:`choose_reactive_gain` holds the reactive planner to the same budget on the same replay (its
alpha scaled), so that the two compare at equal time as the thesis's fig. 3.6 does.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from learn2drive.speed.replay import Vehicle

#: Candidate thresholds: the fraction of the held-out events each flags, most first.
FLAGGED = (0.3, 0.2, 0.15, 0.1, 0.075, 0.05, 0.03, 0.02, 0.01, 0.005, 0.002, 0.001)
#: Candidate multiples of the reactive planner's alpha (1 to 8 in steps of 10 %), least first.
GAINS = tuple(float(g) for g in np.round(1.1 ** np.arange(23), 4))
#: The completion-time budget on the training drive's held-out replay (issue 20's +5 %).
TIME_BUDGET_PCT = 5.0


def ruggedness_by_score(classifier, events) -> tuple[np.ndarray, np.ndarray]:
    """Knots ``(scores, ruggedness)`` of the increasing fit of ``events``' felt ruggedness (1/s) on
    ``classifier``'s score (interpolate with ``np.interp``; flat outside the knots)."""
    from sklearn.isotonic import IsotonicRegression

    score = np.asarray(classifier.decision_function(events), dtype=np.float64)
    iso = IsotonicRegression(increasing=True, out_of_bounds="clip").fit(score, events.ruggedness)
    return np.asarray(iso.X_thresholds_, np.float64), np.asarray(iso.y_thresholds_, np.float64)


def event_targets(predicted, limit, alpha: float, floor: float) -> np.ndarray:
    """The speed (m/s) to arrive at each event at: ``alpha / predicted`` ruggedness, at least
    ``floor``, at most the ``limit`` (no slowing where nothing is predicted: 0 or NaN)."""
    predicted = np.nan_to_num(np.asarray(predicted, np.float64))
    with np.errstate(divide="ignore"):
        target = np.where(predicted > 0, alpha / np.where(predicted > 0, predicted, 1.0), np.inf)
    return np.minimum(np.maximum(target, floor), limit)


#: Leads (m from the rear axle ahead to an event) at which the training replay reads each event's
#: score as ``learn2drive run`` knows it there: run scores an event as its patches fill, from where
#: the lasers first reach it (~20 m ahead on the simulator's roof lasers) to ~12 m, and places no
#: point beyond its ``horizon_m`` (30 m).
def leads_to(horizon_m: float = 30.0, step_m: float = 2.0) -> tuple[float, ...]:
    """The leads :func:`scores_by_lead` reads, ``horizon_m`` down to 0 (m)."""
    return tuple(float(x) for x in np.arange(horizon_m, -step_m / 2, -step_m))


LEADS = leads_to()


def scores_by_lead(classifier, events, leads=LEADS, max_patch_points: int = 100) -> np.ndarray:
    """``(E, len(leads))``: each event's score from only the points its patches held when the rear
    axle was ``lead`` m before it (of those, each patch's newest ``max_patch_points``, as ``run``
    keeps them); NaN while either patch held fewer than 2. Where the car was at a point's time is
    interpolated between the events' times and route positions (each log's events in driving
    order; before the first and after the last at the speed there)."""
    from learn2drive.terrain.dataset import TerrainDataset

    n = len(events)
    out = np.full((n, len(leads)), np.nan)
    counts = np.diff(events.offsets)
    patch = np.repeat(np.arange(2 * n), counts)
    event = patch // 2
    tau = events.points[:, 3]
    route = np.empty(len(tau))
    run_of = np.empty(n, np.int64)
    runs = _runs(events)
    for k, idx in enumerate(runs):
        run_of[idx] = k
    for k, idx in enumerate(runs):
        mine = run_of[event] == k
        t, d, v = events.t[idx], events.distance[idx], events.speed[idx]
        at = tau[mine]
        # before the log's first event and after its last, at the speed the car had there
        route[mine] = np.where(
            at < t[0],
            d[0] - v[0] * (t[0] - at),
            np.where(at > t[-1], d[-1] + v[-1] * (at - t[-1]), np.interp(at, t, d)),
        )
    lead = events.distance[event] - route
    order = np.lexsort((tau, patch))  # by patch, oldest point first
    for k, at in enumerate(leads):
        seen = order[lead[order] >= at]
        held = np.bincount(patch[seen], minlength=2 * n)
        first = np.r_[0, np.cumsum(held)[:-1]]
        rank = np.arange(len(seen)) - first[patch[seen]]  # 0 = the patch's oldest point seen
        seen = seen[rank >= held[patch[seen]] - max_patch_points]
        kept = np.minimum(held, max_patch_points)
        ok = (kept[0::2] >= 2) & (kept[1::2] >= 2)
        if not ok.any():
            continue
        seen = seen[ok[event[seen]]]
        both = np.repeat(ok, 2)
        part = TerrainDataset(
            points=events.points[seen],
            offsets=np.r_[0, np.cumsum(kept[both])],
            laser=events.laser[seen],
            t=events.t[ok],
            shock=events.shock[ok],
            speed=events.speed[ok],
            ruggedness=events.ruggedness[ok],
            distance=events.distance[ok],
            position=events.position[ok],
            meta=events.meta,
        )
        out[ok, k] = classifier.decision_function(part)
    return out


def causal_cap(position, known, leads, threshold, knots, limit, alpha, floor, decel, radius):
    """The cap (m/s) at each ``position`` (an event's, m, increasing) that ``run`` would set: for
    each event ``j`` up to ``leads[0]`` ahead, the score known at that lead (``known[j]``, read at
    the smallest lead of ``leads`` not below it) and, if it reaches ``threshold``, the speed that
    arrives at the planner's speed for the ruggedness it predicts, braking at ``decel`` (m/s^2)
    over the lead less ``radius``."""
    position = np.asarray(position, np.float64)
    n = len(position)
    back = -np.asarray(leads, np.float64)  # increasing
    cap = np.full(n, np.inf)
    for m in range(n):
        i = np.arange(n - m)
        j = i + m
        lead = position[j] - position[i]
        near = lead <= -back[0]
        if not near.any():
            break
        i, j, lead = i[near], j[near], lead[near]
        score = known[j, np.searchsorted(back, -lead, side="right") - 1]
        with np.errstate(invalid="ignore"):
            over = score >= threshold
        if not over.any():
            continue
        i, j, lead, score = i[over], j[over], lead[over], score[over]
        target = event_targets(np.interp(score, *knots), limit[j], alpha, floor)
        reach = np.sqrt(target**2 + 2.0 * decel * np.maximum(lead - radius, 0.0))
        reach[target >= limit[j]] = np.inf
        np.minimum.at(cap, i, reach)
    # the replay applies the speed set at a reading on the way to the next: aim one reading early
    return np.minimum(cap, np.r_[cap[1:], cap[-1]])


def arrival_cap(position, target, decel: float) -> np.ndarray:
    """The cap (m/s) at each ``position`` (m, increasing) that arrives at every later ``target``
    braking at ``decel`` (m/s^2): ``min over j >= i of sqrt(target_j^2 + 2 decel (p_j - p_i))``."""
    position = np.asarray(position, np.float64)
    cap = np.asarray(target, np.float64).copy()
    for i in range(len(cap) - 2, -1, -1):
        reach = math.sqrt(cap[i + 1] ** 2 + 2.0 * decel * (position[i + 1] - position[i]))
        cap[i] = min(cap[i], reach)
    # the replay applies the speed set at a reading on the way to the next: aim one reading early
    return np.minimum(cap, np.r_[cap[1:], cap[-1]])


@dataclasses.dataclass
class OperatingPoint:
    """The chosen ``value`` (of ``name``: ``threshold`` or ``alpha_gain``) and how it was chosen:
    one row per candidate (time and L4 change against limits alone on the training drive's
    held-out replay), the stretch replayed, and why a fallback was taken (``note``)."""

    name: str
    value: float
    table: list[dict]
    stretch_m: float
    events: int
    budget_pct: float = TIME_BUDGET_PCT
    note: str = ""
    gain: float = 1.0  # the threshold's companion: the target is gain x alpha / the ruggedness

    def summary(self) -> dict:
        """As a JSON-able dict (a threshold nothing reaches, +inf, as None)."""
        out = dataclasses.asdict(self)
        out["value"] = self.value if math.isfinite(self.value) else None
        return out


def _runs(events) -> list[np.ndarray]:
    """Indices of each log's events (a dataset concatenates logs, each in driving order)."""
    d = np.asarray(events.distance, np.float64)
    cuts = np.flatnonzero(np.diff(d) < 0) + 1
    return np.split(np.arange(len(d)), cuts)


def choose_threshold(
    classifier,
    events,
    limits,
    planner,
    *,
    knots=None,
    flagged=FLAGGED,
    gains=GAINS,
    budget_pct: float = TIME_BUDGET_PCT,
    vehicle: Vehicle = Vehicle(),
    known=None,
    leads=LEADS,
    radius: float = 0.0,
) -> OperatingPoint:
    """Choose the threshold and the gain on the training drive's held-out ``events`` (a
    TerrainDataset, each log's events in driving order) with ``limits(run_index, distance) -> speed
    limit (m/s)`` per log: of the scores above which the fractions ``flagged`` of the events lie
    and the ``gains``, the pair that cuts the replayed L4 most with a completion time within
    ``budget_pct`` of limits alone; with none within, the highest threshold and gain, said in
    ``note``. The table holds each gain's best row. ``knots`` as :func:`ruggedness_by_score` gives
    (default: fitted on ``events``). With ``known`` (:func:`scores_by_lead` at ``leads``) the
    replay slows for each event only as ``run`` can, from the score known at each lead
    (:func:`causal_cap`); without, from its final score at any distance (the thesis's map)."""
    from learn2drive.speed.replay import replay

    if knots is None:
        knots = ruggedness_by_score(classifier, events)
    score = np.asarray(classifier.decision_function(events), np.float64)
    predicted = np.interp(score, *knots)
    alpha, _ = planner.pair
    decel = vehicle.down / vehicle.step_s
    candidates = [float(np.quantile(score, 1.0 - f)) for f in flagged] if len(score) else []
    rows, best_of_gain = [], []
    point = None
    for gain in gains:

        def drive(road, idx, threshold, gain=gain):
            if known is not None:
                cap = causal_cap(
                    road.position, known[idx], leads, threshold, knots, road.limit,
                    gain * alpha, planner.floor, decel, radius,
                )  # fmt: skip
            else:
                pred = np.where(score[idx] >= threshold, predicted[idx], 0.0)
                target = event_targets(pred, road.limit, gain * alpha, planner.floor)
                cap = arrival_cap(road.position, target, decel)
            return replay(road, None, limit=np.minimum(road.limit, cap), vehicle=vehicle)

        point = _choose("threshold", events, limits, drive, candidates, budget_pct, vehicle)
        for row, f in zip(point.table, flagged):
            row["flagged_pct"] = 100.0 * f
            row["gain"] = float(gain)
        mine = [r for r in point.table if r["time_change_pct"] <= budget_pct]
        rows += mine
        best_of_gain.append(min(mine, key=_better) if mine else point.table[-1])
    if point is None or not point.table:
        return point
    note = ""
    if rows:
        best = min(rows, key=_better)
    else:
        best = best_of_gain[-1]
        note = f"nothing within +{budget_pct:g} % on the training replay: the least slowing taken"
    return dataclasses.replace(
        point, value=best["threshold"], gain=best["gain"], table=best_of_gain, note=note
    )


def _better(row: dict) -> tuple:
    """Order of candidates within the budget: the larger L4 cut, then the less time."""
    return (row["L4_change_pct"], row["time_change_pct"])


def choose_reactive_gain(
    events,
    limits,
    planner,
    *,
    gains=GAINS,
    budget_pct: float = TIME_BUDGET_PCT,
    vehicle: Vehicle = Vehicle(),
) -> OperatingPoint:
    """The reactive planner held to the same budget on the same replay as :func:`choose_gain`:
    the smallest multiple of its alpha (it slows less as alpha grows) within ``budget_pct``."""
    from learn2drive.speed.model import VelocityPlanner
    from learn2drive.speed.replay import replay

    alpha, beta = planner.pair

    def drive(road, idx, gain):
        scaled = VelocityPlanner(alpha=gain * alpha, beta=beta, floor=planner.floor)
        return replay(road, scaled, vehicle=vehicle)

    return _choose("alpha_gain", events, limits, drive, gains, budget_pct, vehicle)


def _choose(name, events, limits, drive, values, budget_pct, vehicle) -> OperatingPoint:
    """Replay each log's held-out events (a map of their felt ruggedness at their positions) with
    limits alone and by ``drive(road, event_indices, value)`` for each of ``values``; the smallest
    value within ``budget_pct`` (else the largest, said in the note)."""
    from learn2drive.shock import RoughnessMap
    from learn2drive.speed.replay import replay

    roads = []
    for k, idx in enumerate(_runs(events)):
        d, keep = np.unique(np.asarray(events.distance, np.float64)[idx], return_index=True)
        if len(d) < 2:
            continue
        idx = idx[keep]
        limit = np.asarray(limits(k, d), np.float64)
        road = RoughnessMap(d, np.asarray(events.ruggedness, np.float64)[idx], limit=limit)
        roads.append((road, idx))
    if not roads or not values:
        fallback = math.inf if name == "threshold" else 1.0
        note = f"no held-out stretch: {name} {fallback:g}"
        return OperatingPoint(name, fallback, [], 0.0, len(events), budget_pct, note)
    base = [replay(road, None, vehicle=vehicle) for road, _ in roads]
    t0 = sum(r.completion_time for r in base)
    l0 = sum(r.l4 for r in base)
    table = []
    for value in values:
        runs = [drive(road, idx, value) for road, idx in roads]
        time_pct = 100 * (sum(r.completion_time for r in runs) / t0 - 1)
        l4_pct = 100 * (sum(r.l4 for r in runs) / l0 - 1) if l0 > 0 else 0.0
        table.append({name: float(value), "time_change_pct": time_pct, "L4_change_pct": l4_pct})
    within = [row for row in table if row["time_change_pct"] <= budget_pct]
    note = ""
    if within:
        best = min(within, key=lambda row: row[name])
    else:
        best = max(table, key=lambda row: row[name])
        note = f"no {name} within +{budget_pct:g} % on the training replay: the largest taken"
    stretch = float(sum(road.position[-1] - road.position[0] for road, _ in roads))
    return OperatingPoint(name, best[name], table, stretch, len(events), budget_pct, note)


def held_out(terrain_model):
    """The terrain part's held-out events (its training events when none were held out)."""
    return terrain_model.test if len(terrain_model.test) else terrain_model.train


def choose_for_bundle(
    bundle, *, reactive: bool = False, causal: bool = True, max_patch_points: int = 100, **kw
) -> OperatingPoint:
    """:func:`choose_threshold` (``reactive``: :func:`choose_reactive_gain`) on a bundle's own
    training drive: its terrain part's classifier and held-out events, the limits of its speed
    part's traces (one per log, in the same order; a log without limits takes the highest limit
    known, as ``run`` does), its planner. ``causal``: each event's score as ``run`` knows it at
    each lead (:func:`scores_by_lead`, patches of ``max_patch_points``)."""
    terrain = bundle.parts["terrain"].model
    speed = bundle.parts["speed"].model
    traces = speed.traces
    known = [np.asarray(tr.limit, float) for tr in traces]
    known = np.concatenate([x[np.isfinite(x)] for x in known]) if known else np.zeros(0)
    stand_in = float(np.max(known)) if len(known) else float(np.max(held_out(terrain).speed))

    def limits(k: int, d: np.ndarray) -> np.ndarray:
        if k < len(traces):
            tr = traces[k]
            ok = np.isfinite(tr.limit) & np.isfinite(tr.position)
            if ok.sum() >= 2:
                return np.interp(d, tr.position[ok], tr.limit[ok])
        return np.full(len(d), stand_in)

    if reactive:
        return choose_reactive_gain(held_out(terrain), limits, speed.planner, **kw)
    clf = terrain.models["self-supervised"]
    events = held_out(terrain)
    if causal:
        kw.setdefault("leads", LEADS)
        kw["known"] = scores_by_lead(clf, events, kw["leads"], max_patch_points)
        kw.setdefault("radius", float(terrain.train.meta.get("radius_m", 0.30)))
    return choose_threshold(clf, events, limits, speed.planner, **kw)


__all__ = [
    "choose_for_bundle",
    "held_out",
    "FLAGGED",
    "GAINS",
    "TIME_BUDGET_PCT",
    "OperatingPoint",
    "arrival_cap",
    "causal_cap",
    "choose_threshold",
    "LEADS",
    "leads_to",
    "scores_by_lead",
    "choose_reactive_gain",
    "event_targets",
    "ruggedness_by_score",
]
