"""``learn2drive speed ...``: the experiments of thesis ch. 2, each writing PNG + JSON into --out and
printing its table."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from learn2drive import outputs
from learn2drive.cli import checks
from learn2drive.errors import ParameterError
from learn2drive.jsonable import to_jsonable
from learn2drive.tables import format_table

# numpy and the speed modules (numba, SciPy) are imported in the commands that use them: every
# ``learn2drive`` call builds this parser, and must not pay for them.
if TYPE_CHECKING:
    from learn2drive.speed import experiments as ex
    from learn2drive.speed.model import VelocityPlanner

ROUTES = ("easy", "mountain", "rough")
#: The names of :data:`learn2drive.shock.PRESETS`, spelled out so that building the parser stays light.
FILTER_PRESETS = ("fir-long", "iir", "thesis", "thesis-literal")


def _figures():
    """The figure module, imported on first use: matplotlib costs every CLI call ~1 s otherwise."""
    from learn2drive.speed import figures

    return figures


def _progress(msg: str) -> None:
    print(f"[speed] {msg}", file=sys.stderr, flush=True)


def _write(out: Path, name: str, payload, fig=None) -> None:
    outputs.write_json(out / f"{name}.json", to_jsonable(payload), indent=1)
    if fig is not None:
        _figures().save(fig, out / f"{name}.png")
    _progress(f"wrote {out / name}.json" + (" and .png" if fig is not None else ""))


def _cell(v):
    import numpy as np

    if isinstance(v, (float, np.floating)):
        return f"{v:.4g}" if np.isfinite(v) else "n/a"  # a value with no meaning here, never a printed NaN
    if isinstance(v, (list, tuple)) and all(isinstance(x, (float, int, np.floating)) for x in v):
        return "-".join(f"{x:.3g}" if np.isfinite(x) else "n/a" for x in v)
    return v


def _print(title: str, rows: list[dict]) -> None:
    print(title)
    print(format_table([{k: _cell(v) for k, v in r.items()} for r in rows]))
    print()


def _planner(args) -> VelocityPlanner:
    from learn2drive.speed.model import VelocityPlanner

    return VelocityPlanner.from_thesis_units(args.alpha, args.beta)


def _road(spec: str, args, seed: int | None = None) -> ex.Road:
    from learn2drive.speed import experiments as ex

    seed = args.seed if seed is None else seed
    t0 = time.perf_counter()
    _progress(f"loading {spec}" + (f" ({args.miles:g} mi, seed {seed})" if spec.startswith("sim:") else ""))
    road = ex.road_from_drive(ex.load_drive(spec, miles=args.miles, seed=seed), preset=args.preset,
                              cruise=getattr(args, "cruise", False))
    _progress(f"  {road.name}: {len(road.shock)} samples in {time.perf_counter() - t0:.1f} s")
    return road


def _check(args, **rules) -> None:
    """Refuse bad options before any work: those every experiment shares (when it has them), and ``rules``."""
    common = {"out": checks.out_dir, "miles": checks.positive, "seed": checks.nonnegative,
              "alpha": checks.positive, "beta": checks.positive, "learn_seed": checks.nonnegative}
    checks.options(args, **{k: v for k, v in common.items() if hasattr(args, k)}, **rules)
    drive = getattr(args, "drive", None)
    if drive is not None and not drive.startswith("sim:"):
        checks.input_path("--drive", drive)


def _need_map(road: ex.Road):
    if road.map is None:
        raise ParameterError(f"{road.name}: {'; '.join(road.notes[-1:])}")
    return road.map


# -- subcommands ---------------------------------------------------------------------------------------
def run_filter_response(args) -> int:
    from learn2drive.speed import experiments as ex

    _check(args, rates=checks.positive)
    res = ex.filter_response(rates=args.rates)
    _print("shock filters: measured response", res.rows())
    _write(args.out, "filter_response", {"filters": res.rows()}, _figures().filter_response(res))
    return 0


def run_map(args) -> int:
    _check(args)
    road = _road(args.drive, args)
    m = _need_map(road)
    summary = road.shock.summary()
    _print(f"{road.name}: shock and ruggedness", [{k: v for k, v in summary.items() if not isinstance(v, list)}])
    _write(args.out, "roughness_map", {"shock": summary, "map": {"position_m": m.position, "g_per_mph": m.g_per_mph}},
           _figures().roughness_map(m, name=road.name))
    return 0


def run_fit(args) -> int:
    from learn2drive.speed import experiments as ex

    _check(args, train_fraction=checks.fraction)
    road = _road(args.drive, args)
    _progress("coordinate descent on (alpha, beta)")
    res = ex.fit_experiment(road, train_fraction=args.train_fraction)
    _print(f"fit to the human of {road.name} (loss eq. 2.4: mph + alpha/beta)", res.rows())
    _write(args.out, "fig_2_3_fit", {"fit": res.fit.summary(), "rows": res.rows()}, _figures().fit(res))
    return 0


def run_events(args) -> int:
    from learn2drive.speed import experiments as ex

    _check(args)
    planner = _planner(args)
    results = []
    for route in (args.easy, args.hard):
        road = _road(f"sim:{route}", args)
        results.append(ex.events(_need_map(road), planner, miles=(0.0, args.miles), name=route))
    _print("per-event shock, velocity controller vs speed limits alone", [r.row() for r in results])
    _write(args.out, "fig_2_4_2_5_events", {"rows": [r.row() for r in results], "events": results},
           _figures().events(results))
    return 0


def run_slowdown(args) -> int:
    from learn2drive.speed import experiments as ex

    _check(args)
    road = _road(f"sim:{args.route}", args)
    res = ex.where_slowed(_need_map(road), _planner(args), name=args.route)
    _print("where the planner slowed", [res.row()])
    _write(args.out, "fig_2_6_slowdown", {"row": res.row(), "result": res}, _figures().where_slowed(res))
    return 0


def run_tradeoff(args) -> int:
    import numpy as np

    from learn2drive.speed import experiments as ex
    from learn2drive.speed.model import VelocityPlanner

    _check(args, betas=checks.at_least(1))
    t0 = time.perf_counter()
    teacher = _road(f"sim:{args.learn_on}", args, seed=args.learn_seed)
    _progress(f"learning (alpha, beta) from the human on {teacher.name}")
    learned_fit = ex.fit_experiment(teacher).fit
    learned = learned_fit.planner
    maps = {r: _need_map(_road(f"sim:{r}", args)) for r in args.routes}
    _progress(f"sweeping beta over {len(args.routes)} routes x {args.betas} values")
    t1 = time.perf_counter()
    res = ex.tradeoff(maps, alpha_g=args.alpha, betas_mph_s=np.geomspace(0.1, 10.0, args.betas), learned=learned)
    sweep_s = time.perf_counter() - t1
    planners = {f"learned ({learned.alpha_g:.3f} G, {learned.beta_mph_s:.3f} mph/s)": learned,
                "race (0.25 G, 1 mph/s)": VelocityPlanner.preset("race")}
    table = ex.route_table(maps, planners)
    for name, m in maps.items():
        best = ex.frontier(m)
        if best is not None:
            table += [s for s in ex.route_table({name: m}, {f"frontier ({best.alpha_g:.2f} G, {best.beta_mph_s:g} mph/s)": best})
                      if s.planner != "limits alone"]
    rows = [{"route": s.route, "planner": s.planner, "L4_change_%": 100 * (s.l4_ratio - 1),
             "time_change_%": 100 * (s.time_ratio - 1), "VDV_change_%": 100 * (s.vdv_ratio - 1),
             "planner_set_%": 100 * s.planner_fraction} for s in table]
    _print(f"{args.miles:g}-mile simulated routes (seed {args.seed}) against speed limits alone; learned on "
           f"{teacher.name}", rows)
    print(f"fig. 2.7 sweep: {len(args.routes)} routes x {args.betas} beta values in {sweep_s:.2f} s "
          f"(whole command {time.perf_counter() - t0:.1f} s)")
    _write(args.out, "fig_2_7_tradeoff", {"rows": rows, "scores": table, "learned": learned_fit.summary(),
                                          "tradeoff": res, "sweep_seconds": sweep_s, "miles": args.miles,
                                          "seed": args.seed}, _figures().tradeoff(res))
    return 0


def run_closed_loop(args) -> int:
    from learn2drive.speed import experiments as ex
    from learn2drive.speed.model import VelocityPlanner

    _check(args)
    planners = {"race (0.25 G, 1 mph/s)": VelocityPlanner.preset("race"),
                f"({args.alpha:g} G, {args.beta:g} mph/s)": _planner(args)}
    if args.learned:
        teacher = _road(f"sim:{args.learn_on}", argparse.Namespace(**{**vars(args), "miles": 10.0}), seed=args.learn_seed)
        learned = ex.fit_experiment(teacher).fit.planner
        planners[f"learned ({learned.alpha_g:.3f} G, {learned.beta_mph_s:.3f} mph/s)"] = learned
    rows = ex.closed_loop(args.routes, planners, miles=args.miles, seed=args.seed, preset=args.preset,
                          progress=_progress)
    table = [{"route": r.route, "planner": r.planner,
              "loop_L4_%": 100 * (r.loop_l4_ratio - 1), "replay_L4_%": 100 * (r.replay_l4_ratio - 1),
              "loop_time_%": 100 * (r.loop_time_ratio - 1), "replay_time_%": 100 * (r.replay_time_ratio - 1),
              "loop_VDV_%": 100 * (r.loop_vdv_ratio - 1), "replay_VDV_%": 100 * (r.replay_vdv_ratio - 1)} for r in rows]
    _print(f"planner in the simulator's loop vs the map replay ({args.miles:g} mi, seed {args.seed}; "
           "changes against speed limits alone; L4 per metre)", table)
    _write(args.out, "closed_loop", {"rows": table, "scores": rows})
    return 0


def run_real(args) -> int:
    from learn2drive.speed import experiments as ex

    _check(args, data=checks.input_dir)
    res = ex.real_data(args.data, preset=args.preset, progress=_progress)
    if res.comma:
        _print("comma2k19 segment (race planner 0.25 G, 1 mph/s; limit = the human's top speed)", [res.comma])
    keys = ("drive", "seconds", "shock_max_g", "ruggedness_p99_g_per_mph", "planner_set_fraction", "race_tracking_mph")
    _print(f"KITTI oxts drives: {len(res.kitti)} used, {len(res.skipped)} skipped", [{k: r[k] for k in keys} for r in res.kitti])
    for s in res.skipped:
        print(f"skipped: {s}")
    if res.fit is not None:
        _print("fit to the KITTI human over all drives (train: first half of each drive's route)", res.fit.rows())
    payload = {"comma2k19": res.comma, "kitti": res.kitti, "skipped": res.skipped,
               "fit": res.fit.fit.summary() if res.fit else None, "fit_rows": res.fit.rows() if res.fit else None}
    _write(args.out, "real_data", payload, _figures().real(res))
    return 0


# -- wiring --------------------------------------------------------------------------------------------
def _common(p, *, drive: bool = False, planner: bool = False, miles: float = 10.0, seed: int = 1) -> None:
    p.add_argument("--out", type=Path, required=True, help="output folder for PNG + JSON")
    p.add_argument("--preset", default="thesis", choices=sorted(FILTER_PRESETS), help="shock filter (default: thesis)")
    p.add_argument("--miles", type=float, default=miles, help=f"length of simulated routes (default {miles:g})")
    p.add_argument("--seed", type=int, default=seed, help=f"simulator seed (default {seed})")
    if drive:
        p.add_argument("--drive", required=True, help="a log path, or sim:<route> (easy, mountain, rough)")
    if planner:
        p.add_argument("--alpha", type=float, default=0.25, help="tolerated shock, G (default 0.25)")
        p.add_argument("--beta", type=float, default=1.0, help="re-acceleration, mph/s (default 1)")


def register(sub) -> None:
    speed = sub.add_parser("speed", help="speed selection (thesis ch. 2): filters, planner, fit, figures 2.3-2.7")
    cmds = speed.add_subparsers(dest="speed_command", required=True, metavar="EXPERIMENT")

    p = cmds.add_parser("filter-response", help="measured response of the shock filters (thesis 40 taps and better)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--rates", type=float, nargs="+", default=[100.0, 10.0], help="sample rates, Hz")
    p.set_defaults(func=run_filter_response)

    p = cmds.add_parser("map", help="shock, ruggedness and the position-tagged roughness map of a drive")
    _common(p, drive=True)
    p.set_defaults(func=run_map)

    p = cmds.add_parser("fit", help="learn (alpha, beta) from a human drive, train/test by position (fig. 2.3)")
    _common(p, drive=True)
    p.add_argument("--train-fraction", type=float, default=0.5)
    p.add_argument("--cruise", action="store_true",
                   help="while learning, scale the limits by the human's median fraction of them")
    p.set_defaults(func=run_fit)

    p = cmds.add_parser("events", help="per-event shock, planner vs limits alone, easy and hard (figs. 2.4, 2.5)")
    _common(p, planner=True, miles=7.0, seed=2)
    p.add_argument("--easy", default="easy", choices=ROUTES)
    p.add_argument("--hard", default="mountain", choices=ROUTES)
    p.set_defaults(func=run_events)

    p = cmds.add_parser("slowdown", help="where the planner slowed, per 1/10 mile (fig. 2.6)")
    _common(p, planner=True, seed=2)
    p.add_argument("--route", default="mountain", choices=ROUTES)
    p.set_defaults(func=run_slowdown)

    p = cmds.add_parser("tradeoff", help="time vs shock, alpha fixed, beta swept (fig. 2.7), and the route table")
    _common(p, seed=2)
    p.add_argument("--alpha", type=float, default=0.25, help="fixed alpha, G (default 0.25)")
    p.add_argument("--betas", type=int, default=20, help="number of beta values, 0.1-10 mph/s (default 20)")
    p.add_argument("--routes", nargs="+", default=list(ROUTES), choices=ROUTES)
    p.add_argument("--learn-on", default="mountain", choices=ROUTES, help="route whose human teaches (default mountain)")
    p.add_argument("--learn-seed", type=int, default=1, help="seed of the teaching drive (default 1)")
    p.set_defaults(func=run_tradeoff)

    p = cmds.add_parser("closed-loop", help="the planner driving the simulator live vs the map-based replay")
    _common(p, planner=True, miles=2.0, seed=3)
    p.add_argument("--routes", nargs="+", default=list(ROUTES), choices=ROUTES)
    p.add_argument("--learned", action="store_true", help="also the pair learned from a 10-mile human drive")
    p.add_argument("--learn-on", default="mountain", choices=ROUTES)
    p.add_argument("--learn-seed", type=int, default=1)
    p.set_defaults(func=run_closed_loop, alpha=1.0, beta=4.0)

    p = cmds.add_parser("real", help="filter and planner on comma2k19 and every KITTI oxts drive; fit to KITTI")
    p.add_argument("--data", type=Path, required=True, help="the shared data folder (holding imu/)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--preset", default="thesis", choices=sorted(FILTER_PRESETS))
    p.set_defaults(func=run_real)


__all__ = ["register"]
