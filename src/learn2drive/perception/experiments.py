"""The learned system judged in closed loop on the simulator, beside the thesis's replay (issue 20).

:func:`learn_on_sim` simulates a human's drive with lasers, writes it as MCAP and runs ``learn`` on
it (the bundle a user would get from ``learn2drive sim`` then ``learn2drive learn``).
:func:`system_loop` drives other simulated roads in closed loop (:mod:`learn2drive.perception.loop`)
with speed limits alone, the bundle's reactive planner and the proactive system, and scores what the
car felt (L4 shock per metre, completion time); beside it, the thesis's evaluation of the same
planner (sec. 2.5.2, fig. 2.7): its replay over the map of shock of the human's drive on each road.
The proactive system's one operating choice (how far it slows,
:mod:`learn2drive.perception.proactive`) is made on the bundle's training drive before any test
drive is driven, and kept in the result.
"""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Sequence
from pathlib import Path

from learn2drive import speed
from learn2drive.perception.loop import LoopScore, drive_and_score
from learn2drive.perception.run import Perception
from learn2drive.progress import Progress, labelled, silent

#: The systems compared, baseline first; ``reactive-budget`` is the reactive planner with its alpha
#: scaled to the proactive system's time budget on the training drive (thesis fig. 3.6 compares the
#: two at equal completion time).
SYSTEMS = ("limits", "reactive", "reactive-budget", "proactive")


def learn_on_sim(
    folder,
    *,
    route: str = "desert",
    miles: float = 10.0,
    seed: int = 1,
    lasers: int = 2,
    resolution_deg: float = 1.0,
    human: str = "calibrated",
    settings: dict | None = None,
    random_state: int = 0,
) -> Path:
    """Simulate ``miles`` of ``route`` with the ``human`` driver model
    (:data:`learn2drive.sim.driver.HUMANS`; the calibrated one, the thesis's desert driver, slows to
    a comfortable shock on rough road and so teaches a planner that slows) and ``lasers`` roof
    lasers, write it into ``folder`` as MCAP and ``learn`` the speed and terrain parts from it;
    returns the bundle folder (``folder/bundle``). The MCAP is removed afterwards (a mile is ~80 MB
    per laser)."""
    from learn2drive.io import write_mcap
    from learn2drive.perception.learn import learn
    from learn2drive.sim import laser_set, simulate

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    drive = simulate(route, miles, seed, lasers=laser_set(lasers, resolution_deg), human=human)
    log = write_mcap(drive, folder / f"train-{route}-{miles:g}mi-seed{seed}.mcap", overwrite=True)
    del drive
    bundle = folder / "bundle"
    if bundle.exists():
        shutil.rmtree(bundle)
    try:
        learn(
            [log],
            out=bundle,
            parts=["speed", "terrain"],
            settings=settings,
            random_state=random_state,
        )
    finally:
        Path(log).unlink(missing_ok=True)
    return bundle


@dataclasses.dataclass
class SystemLoopResult:
    """Every test drive driven by every system (:data:`SYSTEMS`), and the thesis's replay of the
    bundle's planner on the same roads (``replay``: rows of route, seed, time and L4 ratio to speed
    limits alone over the map of the human's drive)."""

    train: dict
    scores: list[LoopScore]
    replay: list[dict]

    def rows(self) -> list[dict]:
        """One row per test drive and system: time and L4 against limits alone on that drive."""
        base = {(s.route, s.seed): s for s in self.scores if s.system == "limits"}
        rows = []
        for s in self.scores:
            b = base[(s.route, s.seed)]
            rows.append(
                {
                    "route": s.route,
                    "seed": s.seed,
                    "system": s.system,
                    "time_s": s.time_s,
                    "time_change_pct": 100 * (s.time_s / b.time_s - 1),
                    "L4_change_pct": 100 * (s.l4 / b.l4 - 1) if b.l4 > 0 else float("nan"),
                    "VDV_change_pct": 100 * (s.vdv / b.vdv - 1) if b.vdv > 0 else float("nan"),
                    "below_limit_pct": 100 * s.below_limit_fraction,
                    "max_over_limit_mph": s.max_over_limit_mph,
                }
            )
        return rows

    def totals(self) -> dict[str, dict[str, float]]:
        """Per system, over all test drives: total time and total L4 against limits alone."""
        out = {}
        base = [s for s in self.scores if s.system == "limits"]
        t0, l0 = sum(s.time_s for s in base), sum(s.l4 for s in base)
        for system in SYSTEMS:
            mine = [s for s in self.scores if s.system == system]
            if not mine:
                continue
            out[system] = {
                "time_change_pct": 100 * (sum(s.time_s for s in mine) / t0 - 1),
                "L4_change_pct": 100 * (sum(s.l4 for s in mine) / l0 - 1),
            }
        return out

    def worst(self, system: str = "proactive") -> dict | None:
        """The test drive where ``system`` cut L4 least against limits alone (its row)."""
        mine = [r for r in self.rows() if r["system"] == system]
        return max(mine, key=lambda r: r["L4_change_pct"]) if mine else None

    def done(self) -> dict[str, bool]:
        """The issue's bar: proactive cuts L4 by >= 30 % for <= +5 % time and beats reactive."""
        tot = self.totals()
        if "proactive" not in tot:
            return {"proactive_cuts_l4_30pct": False, "time_within_5pct": False}
        pro, rea = tot["proactive"], tot["reactive"]
        out = {
            "proactive_cuts_l4_30pct": pro["L4_change_pct"] <= -30.0,
            "time_within_5pct": pro["time_change_pct"] <= 5.0,
            "beats_reactive": pro["L4_change_pct"] < rea["L4_change_pct"],
        }
        if "reactive-budget" in tot:
            same = tot["reactive-budget"]["L4_change_pct"]
            out["beats_reactive_at_same_budget"] = pro["L4_change_pct"] < same
        return out


def system_loop(
    bundle,
    tests: Sequence[tuple[str, int]],
    *,
    miles: float = 10.0,
    lasers: int = 2,
    resolution_deg: float = 1.0,
    preset: str = "thesis",
    progress: Progress = silent,
) -> SystemLoopResult:
    """Drive each ``(route, seed)`` of ``tests`` (``miles`` each) in closed loop with every system
    (:data:`SYSTEMS`; proactive only when the bundle has a terrain part) on a world with the lasers
    the bundle learned with (``lasers`` at ``resolution_deg``), and replay the bundle's planner over
    the map of the human's drive on each road, as the thesis evaluated its planner."""
    from learn2drive.perception.proactive import choose_for_bundle
    from learn2drive.sim import laser_set, simulate

    perception = Perception.load(bundle)
    terrain = "terrain" in perception.bundle.parts
    systems = [s for s in SYSTEMS if terrain or s not in ("proactive", "reactive-budget")]
    operating = same_budget = None
    drivers = {s: perception for s in systems}
    if terrain:  # both operating points chosen on the training drive, before any test drive
        operating = perception.operating = perception.operating_point()
        same_budget = choose_for_bundle(perception.bundle, reactive=True)
        drivers["reactive-budget"] = scaled = Perception.load(bundle)
        model = scaled.bundle.parts["speed"].model
        a, b = model.planner.pair
        model.planner = speed.VelocityPlanner(
            alpha=same_budget.value * a, beta=b, floor=model.planner.floor
        )
    planner = perception.bundle.parts["speed"].model.planner
    scores, replay = [], []
    for route, seed in tests:
        for system in systems:
            score = drive_and_score(
                drivers[system],
                route,
                miles,
                seed,
                "reactive" if system == "reactive-budget" else system,
                lasers=laser_set(lasers, resolution_deg),
                preset=preset,
                progress=labelled(progress, f"{route} seed {seed}: {system}"),
            )
            scores.append(dataclasses.replace(score, system=system))
        road = speed.experiments.road_from_drive(simulate(route, miles, seed, lasers=0)).map
        for row in speed.experiments.route_table({route: road}, {"reactive (replay)": planner}):
            if row.planner != "limits alone":
                replay.append(
                    {
                        "route": route,
                        "seed": seed,
                        "time_change_pct": 100 * (row.time_ratio - 1),
                        "L4_change_pct": 100 * (row.l4_ratio - 1),
                    }
                )
    train = {
        "bundle": str(bundle),
        "alpha_g": planner.alpha_g,
        "beta_mph_s": planner.beta_mph_s,
        "terrain": "learned"
        if "terrain" in perception.bundle.parts
        else perception.bundle.skipped.get("terrain", "not learned"),
        "logs": [e.get("log") for e in perception.bundle.logs],
        "miles": miles,
        "lasers": lasers,
        "resolution_deg": resolution_deg,
        "proactive": operating.summary() if operating is not None else None,
        "reactive_budget": same_budget.summary() if same_budget is not None else None,
    }
    return SystemLoopResult(train, scores, replay)


__all__ = ["SYSTEMS", "SystemLoopResult", "learn_on_sim", "system_loop"]
