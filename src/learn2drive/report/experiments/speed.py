"""Chapter 2 (speed selection) through :mod:`learn2drive.speed.experiments` and its figures.

On the simulator, the human driver of one drive teaches (alpha, beta) and other drives (seed + 1)
are the roads it is evaluated on, as the thesis learned on the 2004 route and evaluated on others.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from learn2drive import shock, speed
from learn2drive.io import MILE, G, open_drive
from learn2drive.progress import reporter
from learn2drive.report import thesis
from learn2drive.report.experiments.common import save, sim_drive
from learn2drive.report.registry import DRIVE, Experiment, Outcome, Table, register

EXPERIMENTS = "learn2drive.speed.experiments"
FIGURES = "learn2drive.speed.figures"
#: Fig. 2.7's four desert routes ('flat', the smooth sensor-test road, is not one); the hard ones.
ROUTES = ("easy", "mountain", "rough", "desert")
HARD_ROUTES = ("mountain", "rough")
TEACHER = "mountain"


def _modules(*names: str) -> tuple[str, ...]:
    return tuple(f"{EXPERIMENTS}:{n}" for n in names) + (FIGURES, "learn2drive.sim:simulate")


def _miles(quick: bool) -> float:
    return 2.0 if quick else 10.0


def _road(route: str, miles: float, seed: int, human: str | None = None):
    return speed.experiments.road_from_drive(sim_drive(route, miles, seed, human=human))


def _table(title: str, rows: list[dict]) -> Table:
    """Rows of dicts as a table; values stay values (the report formats every cell)."""
    cols = list(rows[0]) if rows else []
    return Table(title, cols, [[r[c] for c in cols] for r in rows])


# -- fig. 2.2: the shock filter
# ------------------------------------------------------------------------
def filter_params(quick: bool) -> dict:
    return {
        "presets": ["thesis-literal", "thesis", "fir-long", "iir"],
        "rates_hz": [100.0, 10.0],
        "route": TEACHER,
        "miles": _miles(quick),
    }


def run_filter(data, out: Path, seed: int, quick: bool) -> Outcome:
    """The measured response of the thesis's 40-tap band-pass (and better designs), and raw vs
    filtered IMU z on a simulated rough stretch (fig. 2.2)."""

    p = filter_params(quick)
    res = speed.experiments.filter_response(p["presets"], p["rates_hz"])
    literal = next(r for r in res.responses if r.name == "thesis-literal" and r.fs == 100.0)
    drive = sim_drive(p["route"], p["miles"], seed)
    series = shock.extract_shock(drive, preset="thesis")
    imu = drive.first("imu")
    k = int(np.argmax(np.abs(drive.meta["truth"].shock)))  # the roughest moment of the drive
    win = slice(max(0, k - 300), k + 300)
    fig, ax = plt.subplots(figsize=(10, 3.5), constrained_layout=True)
    ax.plot(imu.t[win], imu["accel"][win, 2] / G - 1.0, lw=0.6, color="0.55", label="raw z - 1 G")
    ax.plot(
        series.t[win],
        series.shock[win] / G,
        lw=1.0,
        color="tab:red",
        label="band-passed (thesis preset)",
    )
    ax.set(
        xlabel="time (s)",
        ylabel="acceleration (G)",
        title=f"raw vs filtered IMU z around the roughest moment of {drive.name}",
    )
    ax.legend(loc="upper right", fontsize=8)
    metrics = {
        "taps": literal.length,
        "band_low_hz": literal.passband_hz[0],
        "band_high_hz": literal.passband_hz[1],
        "rate_hz": literal.fs,
        "gravity_leak_g": literal.gravity_leak / G,
    }
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(speed.figures.plot_filter_response(res), out, "filter_response"),
                "Measured gain of each shock filter at 100 Hz and at KITTI's 10 "
                "Hz; the grey band is the nominal 0.3-12 Hz. Our 'band' numbers "
                "above are the literal 40-tap design's measured -3 dB band.",
            ),
            (
                save(fig, out, "raw_vs_filtered"),
                "Fig. 2.2 counterpart: raw and filtered vertical acceleration.",
            ),
        ],
        tables=[_table("measured filter responses", res.rows())],
        data=[f"learn2drive.sim route {p['route']!r}, {p['miles']:g} mi, seed {seed} (no laser)"],
        notes=[
            "A 40-tap FIR at 100 Hz cannot hold a 0.3 Hz edge: the "
            "literal design passes DC (gravity leak above); the "
            "'thesis' preset is the project's faithful-in-intent design."
        ],
    )


register(
    Experiment(
        name="speed.fig2_2_filter",
        title="The shock filter: true response, raw vs filtered",
        thesis="Fig. 2.2",
        thesis_data="Stanley's IMU at 100 Hz",
        run=run_filter,
        modules=_modules("filter_response"),
        references=thesis.SHOCK_FILTER,
        params=filter_params,
    )
)


# -- fig. 2.3: learning alpha and beta from a human
# ----------------------------------------------------
def _fit_outcome(res, out: Path, data: list[str], note: str = "") -> Outcome:
    f = res.fit
    s = f.summary()
    metrics = {
        "alpha_g": f.alpha_g,
        "beta_mph_s": f.beta_mph_s,
        "route_miles": (s["train_length_m"] + s["test_length_m"]) / MILE,
        "train_loss": f.train_loss,
        "test_loss": f.test_loss,
        "race_test_loss": f.race_test,
        "constant_test_loss": f.constant_test,
        "limits_test_loss": f.limits_test,
        "evaluations": f.evaluations,
    }
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(speed.figures.plot_human_vs_planner_speed(res), out, "fit"),
                "Fig. 2.3 counterpart: the human's speed and the learned planner's, training part "
                "(top) and test part (bottom) of the route.",
            )
        ],
        tables=[_table("loss (eq. 2.4) of the learned pair against baselines", res.rows())],
        data=data,
        notes=[note] if note else [],
    )


def fit_params(quick: bool) -> dict:
    # The calibrated human slows for rough road as the thesis's human did (docs/human_driver.md);
    # the presets' near-limit human barely does, which leaves nothing to learn.
    return {
        "route": TEACHER,
        "miles": _miles(quick),
        "train_fraction": 0.5,
        "grid": 9,
        "human": "calibrated",
    }


def run_fit(data, out: Path, seed: int, quick: bool) -> Outcome:
    p = fit_params(quick)
    res = speed.experiments.fit_experiment(
        _road(p["route"], p["miles"], seed, human=p["human"]),
        train_fraction=p["train_fraction"],
        grid=p["grid"],
    )
    return _fit_outcome(
        res,
        out,
        [
            f"learn2drive.sim route {p['route']!r}, {p['miles']:g} mi, seed {seed}, "
            f"the {p['human']!r} human driver (docs/human_driver.md)"
        ],
    )


register(
    Experiment(
        name="speed.fig2_3_fit",
        title="Learning alpha and beta from a human driver",
        thesis="Fig. 2.3",
        thesis_data="a human's 1.91-mile drive on the 2004 Grand Challenge route",
        run=run_fit,
        modules=_modules("fit_experiment", "road_from_drive"),
        references=thesis.SPEED_FIT,
        params=fit_params,
    )
)


def run_fit_log(data, out: Path, seed: int, quick: bool) -> Outcome:

    p = fit_params(quick)
    res = speed.experiments.fit_experiment(
        speed.experiments.road_from_drive(open_drive(data)),
        train_fraction=p["train_fraction"],
        grid=p["grid"],
    )
    return _fit_outcome(res, out, [f"the log {data}"])


register(
    Experiment(
        name="speed.fig2_3_fit_log",
        title="Learning alpha and beta from the human of one real log",
        thesis="Fig. 2.3",
        thesis_data="a human's 1.91-mile drive on the 2004 Grand Challenge route",
        run=run_fit_log,
        modules=_modules("fit_experiment", "road_from_drive"),
        needs=(DRIVE,),
        references=thesis.SPEED_FIT,
        params=lambda quick: {
            k: v for k, v in fit_params(quick).items() if k in ("train_fraction", "grid")
        },
    )
)


def real_params(quick: bool) -> dict:
    return {"preset": "thesis", "train_fraction": 0.5}


def run_real(data, out: Path, seed: int, quick: bool) -> Outcome:
    """Filter and planner on the comma2k19 segment and every KITTI oxts drive; fit to the KITTI
    human."""

    p = real_params(quick)
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore", shock.BandClippedWarning
        )  # KITTI is 10 Hz: every row notes its clipped band
        res = speed.experiments.real_data(
            data, preset=p["preset"], train_fraction=p["train_fraction"]
        )
    metrics = {"kitti_drives": len(res.kitti), "kitti_skipped": len(res.skipped)}
    tables, figs = (
        [],
        [
            (
                save(speed.figures.plot_real_drives(res), out, "real"),
                "KITTI oxts drives: ruggedness vs the human's "
                f"speed ({len(res.kitti)} usable drives; "
                f"{len(res.skipped)} skipped, listed in the notes), and the fit's loss against "
                "baselines.",
            )
        ],
    )
    if res.fit is not None:
        f = res.fit.fit
        metrics.update(
            alpha_g=f.alpha_g,
            beta_mph_s=f.beta_mph_s,
            route_miles=(f.summary()["train_length_m"] + f.summary()["test_length_m"]) / MILE,
            test_loss=f.test_loss,
            constant_test_loss=f.constant_test,
            race_test_loss=f.race_test,
        )
        tables.append(_table("fit to the KITTI human (loss eq. 2.4)", res.fit.rows()))
        figs.append(
            (
                save(speed.figures.plot_human_vs_planner_speed(res.fit), out, "fit_kitti"),
                f"Fig. 2.3 on the first KITTI drive; the fit and its losses are over all "
                f"{len(res.fit.names)} usable drives.",
            )
        )
    if res.comma:
        tables.append(_table("comma2k19 segment (race planner)", [res.comma]))
    if res.kitti:
        tables.append(_table("KITTI oxts drives", res.kitti))
    used = [str(Path(data) / "imu" / "kitti_oxts")] + (
        [str(Path(data) / "imu" / "comma2k19")] if res.comma else []
    )
    return Outcome(metrics=metrics, figures=figs, tables=tables, data=used, notes=res.skipped)


register(
    Experiment(
        name="speed.fig2_3_real",
        title="Filter and planner on real drives; learning from the KITTI human",
        thesis="Fig. 2.3, sec. 2.4.3",
        thesis_data="a human's 1.91-mile drive on the 2004 Grand Challenge route",
        run=run_real,
        modules=_modules("real_data"),
        needs=("imu/kitti_oxts",),
        references=thesis.SPEED_FIT,
        params=real_params,
    )
)


# -- figs. 2.4 / 2.5: per-event shock on easy and hard terrain
# -----------------------------------------
def events_params(quick: bool) -> dict:
    return {
        "easy": "easy",
        "hard": TEACHER,
        "miles": 2.0 if quick else 7.0,
        "alpha_g": 0.25,
        "beta_mph_s": 1.0,
        "event_m": 5.0,
    }


def run_events(data, out: Path, seed: int, quick: bool) -> Outcome:

    p = events_params(quick)
    planner = speed.VelocityPlanner.from_thesis_units(p["alpha_g"], p["beta_mph_s"])
    results = [
        speed.experiments.events(
            _road(r, p["miles"], seed + 1).map,
            planner,
            miles=(0.0, p["miles"]),
            event_m=p["event_m"],
            name=r,
        )
        for r in (p["easy"], p["hard"])
    ]
    rows = [r.row() for r in results]
    metrics = {}
    for which, row in zip(("easy", "hard"), rows):
        metrics[f"{which}_events"] = row["events"]
        metrics[f"{which}_above_alpha_limits"] = row["above_alpha_limits"]
        metrics[f"{which}_above_alpha_planner"] = row["above_alpha_planner"]
        metrics[f"{which}_mean_shock_ratio"] = row["mean_ratio"]
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(speed.figures.plot_event_shock(results), out, "events"),
                "Figs. 2.4 and 2.5 counterparts: peak shock per event with the velocity "
                "controller vs speed limits alone, easy route (left) and hard route (right).",
            )
        ],
        tables=[_table("per-event shock", rows)],
        data=[
            f"learn2drive.sim routes {p['easy']!r} and "
            f"{p['hard']!r}, {p['miles']:g} mi, seed {seed + 1}"
        ],
    )


register(
    Experiment(
        name="speed.fig2_4_2_5_events",
        title="Shock per event, easy and hard terrain",
        thesis="Figs. 2.4, 2.5",
        thesis_data="miles 0-7 and 122-129 of the 2005 Grand Challenge route",
        run=run_events,
        modules=_modules("events"),
        params=events_params,
    )
)


# -- fig. 2.6: where the planner slowed
# ----------------------------------------------------------------
def slowdown_params(quick: bool) -> dict:
    return {
        "route": TEACHER,
        "miles": _miles(quick),
        "alpha_g": 0.25,
        "beta_mph_s": 1.0,
        "bin_miles": 0.1,
    }


def run_slowdown(data, out: Path, seed: int, quick: bool) -> Outcome:

    p = slowdown_params(quick)
    road = _road(p["route"], p["miles"], seed + 1).map
    planner = speed.VelocityPlanner.from_thesis_units(p["alpha_g"], p["beta_mph_s"])
    res = speed.experiments.where_slowed(road, planner, bin_miles=p["bin_miles"], name=p["route"])
    base, run = speed.replay(road, None), speed.replay(road, planner)
    metrics = {
        "planner_fraction_pct": 100 * res.planner_fraction,
        "shock_reduction_pct": 100 * (1 - run.l4 / base.l4),
        "time_increase_pct": 100 * (run.completion_time / base.completion_time - 1),
        "largest_cut_mph": float(res.max_cut_mph.max()),
        "above_alpha_pct": 100 * float(np.mean(np.abs(base.shock) > p["alpha_g"] * G)),
    }
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(speed.figures.plot_where_slowed(res), out, "where_slowed"),
                "Fig. 2.6 counterpart: largest speed cut per "
                "1/10 mile above the road's ruggedness.",
            )
        ],
        tables=[_table("where the planner slowed", [res.row()])],
        data=[f"learn2drive.sim route {p['route']!r}, {p['miles']:g} mi, seed {seed + 1}"],
        notes=[
            "Shock reduction here is in L4 (sum of shock^4) on the simulated route, the thesis's "
            "52 % is its race figure."
        ],
    )


register(
    Experiment(
        name="speed.fig2_6_slowdown",
        title="Where the planner slowed",
        thesis="Fig. 2.6",
        thesis_data="the 2005 Grand Challenge race log",
        run=run_slowdown,
        modules=_modules("where_slowed"),
        references={**thesis.SPEED_RACE, **thesis.SPEED_ABOVE_ALPHA},
        params=slowdown_params,
    )
)


# -- fig. 2.7: time vs shock
# ---------------------------------------------------------------------------
def tradeoff_params(quick: bool) -> dict:
    return {
        "routes": list(ROUTES),
        "miles": _miles(quick),
        "teacher": TEACHER,
        "alpha_g": 0.25,
        "betas": 8 if quick else 20,
        "beta_range_mph_s": [0.1, 10.0],
    }


def run_tradeoff(data, out: Path, seed: int, quick: bool) -> Outcome:

    p = tradeoff_params(quick)
    learned = speed.experiments.fit_experiment(_road(p["teacher"], p["miles"], seed)).fit.planner
    maps = {r: _road(r, p["miles"], seed + 1).map for r in p["routes"]}
    res = speed.experiments.tradeoff(
        maps,
        alpha_g=p["alpha_g"],
        betas_mph_s=np.geomspace(*p["beta_range_mph_s"], p["betas"]),
        learned=learned,
    )
    table = speed.experiments.route_table(
        maps, {"learned": learned, "race (0.25 G, 1 mph/s)": speed.VelocityPlanner.preset("race")}
    )
    rows = [
        {
            "route": s.route,
            "planner": s.planner,
            "alpha_g": s.alpha_g,
            "beta_mph_s": s.beta_mph_s,
            "L4_change_pct": 100 * (s.l4_ratio - 1),
            "time_change_pct": 100 * (s.time_ratio - 1),
            "VDV_change_pct": 100 * (s.vdv_ratio - 1),
            "planner_set_pct": 100 * s.planner_fraction,
        }
        for s in table
    ]
    marks = list(res.learned.values())
    reduction = [100 * (1 - s.l4_ratio) for s in marks]
    increase = [100 * (s.time_ratio - 1) for s in marks]
    # The thesis's trade-off read off the curves: the most a beta cuts L4 for at most +5 % time.
    within = {r: 100 * (1 - res.least_l4_within(r, 0.05)) for r in HARD_ROUTES if r in maps}
    metrics = {
        "curve_reduction_within_5pct_min_pct": min(within.values()),
        **{f"curve_reduction_within_5pct_{r}_pct": v for r, v in within.items()},
        "shock_reduction_min_pct": min(reduction),
        "shock_reduction_max_pct": max(reduction),
        "time_increase_min_pct": min(increase),
        "time_increase_max_pct": max(increase),
        "alpha_g": p["alpha_g"],
        "learned_alpha_g": learned.alpha_g,
        "learned_beta_mph_s": learned.beta_mph_s,
    }
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(speed.figures.plot_shock_time_tradeoff(res), out, "tradeoff"),
                "Fig. 2.7 counterpart: completion time vs L4 shock relative to speed limits alone, "
                "alpha fixed, beta varied; stars: the pair learned from the human.",
            )
        ],
        tables=[_table("every planner on every route against speed limits alone", rows)],
        data=[
            f"learn2drive.sim: teacher {p['teacher']!r} seed {seed}; routes "
            f"{', '.join(p['routes'])} seed {seed + 1}; {p['miles']:g} mi each"
        ],
        notes=[
            "'learned' reduction and increase are at the pair learned from the simulated human "
            "(alpha not fixed), as the thesis's asterisks are at its learned pair.",
            "'curve reduction within 5 pct' is the most a beta on the alpha = 0.25 G curve cuts L4 "
            "for at most +5 % completion time, on each hard route.",
            "The teacher here is the default near-limit human. The pair learned from the "
            "calibrated human of fig. 2.3 is more cautious: on roads mapped from that human "
            "(seed 2, 10 mi) it gives 0.016 x L4 for +7.6 % time on 'mountain' and 0.105 x L4 for "
            "+13.3 % on 'rough', beyond the thesis's +5 % (docs/human_driver.md).",
        ],
    )


register(
    Experiment(
        name="speed.fig2_7_tradeoff",
        title="Completion time vs shock on four routes",
        thesis="Fig. 2.7",
        thesis_data="four desert routes (2004 and 2005 Grand Challenge, two near Phoenix)",
        run=run_tradeoff,
        modules=_modules("tradeoff", "route_table", "fit_experiment"),
        references=thesis.SPEED_TRADEOFF,
        params=tradeoff_params,
    )
)


# -- beyond the thesis: the planner in the loop
# --------------------------------------------------------
def loop_params(quick: bool) -> dict:
    return {
        "routes": [TEACHER] if quick else [TEACHER, "rough"],
        "miles": 1.0 if quick else 2.0,
        "alpha_g": 0.25,
        "beta_mph_s": 1.0,
    }


def run_closed_loop(data, out: Path, seed: int, quick: bool) -> Outcome:
    """The race planner driving the simulator live (causal filter, raw IMU every 10 ms) against the
    thesis's map replay of the same planner: does the offline evaluation predict the loop?"""
    import dataclasses

    p = loop_params(quick)
    planner = speed.VelocityPlanner.from_thesis_units(p["alpha_g"], p["beta_mph_s"])
    rows = speed.experiments.closed_loop(
        p["routes"],
        {"race (0.25 G, 1 mph/s)": planner},
        miles=p["miles"],
        seed=seed + 2,
        progress=reporter("closed loop"),
    )
    table = [dataclasses.asdict(r) for r in rows]
    metrics = {}
    for r in rows:
        metrics[f"{r.route}: loop L4 change %"] = 100 * (r.loop_l4_ratio - 1)
        metrics[f"{r.route}: replay L4 change %"] = 100 * (r.replay_l4_ratio - 1)
        metrics[f"{r.route}: loop time change %"] = 100 * (r.loop_time_ratio - 1)
        metrics[f"{r.route}: replay time change %"] = 100 * (r.replay_time_ratio - 1)
    return Outcome(
        metrics=metrics,
        tables=[_table("closed loop vs map replay, relative to speed limits alone", table)],
        data=[
            f"learn2drive.sim routes {', '.join(p['routes'])}, {p['miles']:g} mi, seed {seed + 2}"
        ],
        notes=[
            "L4 is per metre here (sum of shock^4 x distance) "
            "so that runs at different speeds compare."
        ],
    )


register(
    Experiment(
        name="speed.closed_loop",
        title="Beyond the thesis: the planner driving live vs the map replay",
        thesis="sec. 2.5.2 (evaluation method)",
        thesis_data="map replay only",
        run=run_closed_loop,
        modules=_modules("closed_loop"),
        params=loop_params,
    )
)


# -- issue 20: the learned system (speed and terrain parts) driving in closed loop
# ------------------------------------------------------------------------------------------------
#: Issue 20's size: learned on one 10-mile drive, driven on 10-mile drives of each hard route
#: (``run_system_loop(..., issue_size=True)``). With the lasers cast in the loop a proactive mile
#: costs ~160 CPU s (benchmarks/README.md, closed loop): some 2 CPU hours, past the report's hour.
ISSUE_SIZE = {"train_miles": 10.0, "test_miles": 10.0}


def system_loop_params(quick: bool, issue_size: bool = False) -> dict:
    p = {
        "train_route": "desert",
        "train_miles": 1.2 if quick else 3.0,
        "human": "calibrated",
        "tests": ["desert"] if quick else list(HARD_ROUTES),
        "test_miles": 0.1 if quick else 2.0,
        "lasers": 2,
        "resolution_deg": 1.0,
        "terrain": {"restarts": 1, "sweeps": 2} if quick else {},
    }
    return {**p, **ISSUE_SIZE} if issue_size else p


def run_system_loop(data, out: Path, seed: int, quick: bool, issue_size: bool = False) -> Outcome:
    """``learn`` on one simulated drive with lasers; then the bundle drives other roads in closed
    loop (speed limits alone, the reactive planner, the proactive system) beside the thesis's
    replay of the same planner over the map of the human's drive on each road."""
    import dataclasses

    from learn2drive.perception import experiments as loop_experiments
    from learn2drive.perception import figures as loop_figures

    p = system_loop_params(quick, issue_size)
    bundle = loop_experiments.learn_on_sim(
        out / "work",
        route=p["train_route"],
        miles=p["train_miles"],
        seed=seed + 10,
        lasers=p["lasers"],
        resolution_deg=p["resolution_deg"],
        human=p["human"],
        settings={"terrain": p["terrain"]} if p["terrain"] else None,
        random_state=seed,
    )
    tests = [(route, seed + 11 + i) for i, route in enumerate(p["tests"])]
    res = loop_experiments.system_loop(
        bundle,
        tests,
        miles=p["test_miles"],
        lasers=p["lasers"],
        resolution_deg=p["resolution_deg"],
        progress=reporter("closed loop (m)"),
    )
    totals = res.totals()
    metrics = {
        f"{system}: {what} %": v for system, row in totals.items() for what, v in row.items()
    }
    for r in res.replay:
        metrics[f"replay {r['route']}: L4_change %"] = r["L4_change_pct"]
        metrics[f"replay {r['route']}: time_change %"] = r["time_change_pct"]
    worst = res.worst()
    if worst is not None:
        metrics["proactive, worst drive: L4_change %"] = worst["L4_change_pct"]
        metrics["proactive, worst drive: time_change %"] = worst["time_change_pct"]
    op, same = res.train["proactive"], res.train["reactive_budget"]
    done = res.done()
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(loop_figures.plot_closed_loop_tradeoff(res), out, "closed_loop_system"),
                "Completion time vs L4 shock against speed limits alone: the learned reactive "
                "and proactive systems driving in closed loop (filled) and the thesis's map "
                "replay of the same planner (hollow, fig. 2.7's method).",
            )
        ],
        tables=[
            _table("closed loop, each test drive against speed limits alone", res.rows()),
            _table("map replay of the bundle's planner (thesis 2.5.2)", res.replay),
            *(
                [
                    _table(
                        "proactive operating point on the training replay: each gain's best",
                        op["table"],
                    )
                ]
                if op
                else []
            ),
        ],
        data=[
            f"learn2drive.sim: learned on {p['train_route']!r} {p['train_miles']:g} mi seed "
            f"{seed + 10}, {p['human']} human ({p['lasers']} lasers at {p['resolution_deg']:g} "
            "deg); driven on "
            + ", ".join(f"{r} seed {s}" for r, s in tests)
            + f", {p['test_miles']:g} mi each"
        ],
        notes=[
            f"bundle: alpha {res.train['alpha_g']:.3f} G, beta {res.train['beta_mph_s']:.3f} "
            f"mph/s; terrain part: {res.train['terrain']}",
            *(
                [
                    "proactive operating choice, made on the training drive only and fixed before "
                    f"the test drives: score threshold {op['value']:.4g} and gain {op['gain']:g} "
                    "(the events scoring above it slow the car to gain x alpha / the ruggedness "
                    "their score predicts), the pair cutting L4 most within "
                    f"+{op['budget_pct']:g} % time on a replay of the training drive's "
                    f"{op['events']} held-out events ({op['stretch_m']:.0f} m) {op['note']}".strip()
                ]
                if op
                else []
            ),
            *(
                [
                    f"reactive-budget: the reactive planner with alpha x {same['value']:g}, the "
                    f"smallest multiple within +{same['budget_pct']:g} % time on the same training "
                    "replay (the proactive system's budget; fig. 3.6 compares at equal time)"
                ]
                if same
                else []
            ),
            *(
                [
                    f"worst test drive (proactive): {worst['route']} seed {worst['seed']}, L4 "
                    f"{worst['L4_change_pct']:+.1f} %, time {worst['time_change_pct']:+.1f} %"
                ]
                if worst
                else []
            ),
            "issue 20's bar (proactive: L4 -30 % or better, time +5 % or less, beats reactive): "
            + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in done.items()),
            "L4 is per metre (sum of shock^4 x distance) of the shock the speed part's filter "
            "extracts from the recorded IMU, so that drives at different speeds compare.",
        ],
        details={"train": res.train, "scores": [dataclasses.asdict(s) for s in res.scores]},
    )


register(
    Experiment(
        name="speed.closed_loop_system",
        title="Beyond the thesis: the learned system driving in closed loop vs the map replay",
        thesis="sec. 2.5.2, fig. 2.7 (evaluation method); sec. 3.8.2 (proactive)",
        thesis_data="map replay only",
        run=run_system_loop,
        modules=(
            "learn2drive.perception.experiments:system_loop",
            "learn2drive.perception.figures:plot_closed_loop_tradeoff",
            "learn2drive.sim:LiveSim",
        ),
        params=system_loop_params,
        full_only=True,  # learning a terrain part takes a 1.2-mile drive; `demo` drives the loop
    )
)
