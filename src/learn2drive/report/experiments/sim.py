"""The registered experiments: each calls one part's public API and turns its result into an
:class:`~learn2drive.report.registry.Outcome` (our numbers under the thesis's keys, figures as PNG).

Simulated drives are shared between experiments of one run through :func:`sim_drive` (same route,
length and seed: same drive), so the demo simulates each world once.
"""

from __future__ import annotations

import functools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from learn2drive.io import MILE, MPH  # noqa: E402
from learn2drive.report.registry import Experiment, Outcome, register  # noqa: E402

G = 9.80665


def save(fig, folder: Path, name: str) -> str:
    """Write ``fig`` as ``folder/name.png`` (fixed metadata, so the same figure gives the same bytes)
    and close it; returns the file name."""
    fname = f"{name}.png"
    fig.savefig(folder / fname, dpi=100, metadata={"Software": None})
    plt.close(fig)
    return fname


@functools.lru_cache(maxsize=8)
def sim_drive(route: str, miles: float, seed: int, lasers: int | None = 0, driver: str = "human"):
    """One simulated drive, memoised for the run (experiments must not modify it)."""
    from learn2drive.sim import simulate

    return simulate(route, miles, seed, driver=driver, lasers=lasers)


# --------------------------------------------------------------------------------------------- sim

def _sim_params(quick: bool) -> dict:
    return {"route": "mountain", "miles": 1.0 if quick else 10.0}


def run_sim_route(data, out: Path, seed: int, quick: bool) -> Outcome:
    """The simulated world the simulator-only experiments drive on: elevation, limits, the human's
    speed, shock felt and the rough stretches."""
    p = _sim_params(quick)
    drive = sim_drive(p["route"], p["miles"], seed)
    truth = drive.meta["truth"]
    route = drive.meta["route"]
    x = truth.distance / MILE
    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True, constrained_layout=True)
    ax[0].plot(x, truth.route.elevation(truth.distance), color="0.3")
    for st in route["stretches"]:
        ax[0].axvspan(st["start_m"] / MILE, st["end_m"] / MILE, color="tab:orange", alpha=0.25, lw=0)
    ax[0].set_ylabel("elevation (m)")
    ax[0].set_title(f"simulated route {route['name']!r} ({route['difficulty']}), seed {seed}: "
                    "rough stretches shaded")
    ax[1].plot(x, drive["speed_limit"]["speed_limit"] / MPH, label="speed limit", color="0.5")
    ax[1].plot(x, truth.speed / MPH, label="human driver", color="tab:blue")
    ax[1].set_ylabel("speed (mph)")
    ax[1].legend(loc="lower right")
    ax[2].plot(x, truth.shock / G, lw=0.5, color="tab:red")
    ax[2].set_ylabel("true shock (G)")
    ax[2].set_xlabel("position along the route (miles)")
    fig_name = save(fig, out, "route")
    metrics = {
        "miles": float(route["length_m"] / MILE),
        "duration_s": float(truth.t[-1] - truth.t[0]),
        "rough_fraction_pct": 100.0 * float(route["rough_fraction"]),
        "rough_stretches": len(route["stretches"]),
        "mean_speed_mph": float(np.mean(truth.speed) / MPH),
        "max_shock_g": float(np.max(np.abs(truth.shock)) / G),
    }
    return Outcome(metrics=metrics, figures=[(fig_name, "The simulated route: elevation with rough stretches, "
                                                        "speed limits and the human driver's speed, true shock.")],
                   data=[f"learn2drive.sim route {p['route']!r}, {p['miles']:g} mi, seed {seed}"])


register(Experiment(
    name="sim.route", title="The simulated world", thesis="the Grand Challenge routes (ch. 2, 3)",
    run=run_sim_route, modules=("learn2drive.sim:simulate",), params=_sim_params))
