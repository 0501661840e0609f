"""Figures of the system-level experiments (:mod:`learn2drive.perception.experiments`)."""

from __future__ import annotations

import matplotlib.pyplot as plt

from learn2drive.perception.experiments import SystemLoopResult

_STYLE = {
    "reactive": ("o", "tab:blue", "reactive, closed loop"),
    "reactive-budget": ("^", "tab:green", "reactive, alpha for +5 % on training, closed loop"),
    "proactive": ("s", "tab:red", "proactive, closed loop"),
}


def plot_closed_loop_tradeoff(result: SystemLoopResult):
    """Completion time against L4 shock, both relative to speed limits alone, of the reactive and
    proactive systems driving each test road in closed loop (filled), and of the thesis's replay of
    the same planner over the map of the human's drive on that road (hollow): the axes of the
    thesis's fig. 2.7."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    rows = result.rows()
    for system, (marker, color, label) in _STYLE.items():
        mine = [r for r in rows if r["system"] == system]
        if mine:
            ax.scatter(
                [r["time_change_pct"] for r in mine],
                [r["L4_change_pct"] for r in mine],
                marker=marker,
                color=color,
                label=label,
                zorder=3,
            )
            for r in mine:
                ax.annotate(
                    f"{r['route']} {r['seed']}",
                    (r["time_change_pct"], r["L4_change_pct"]),
                    fontsize=7,
                    xytext=(3, 3),
                    textcoords="offset points",
                )
    if result.replay:
        ax.scatter(
            [r["time_change_pct"] for r in result.replay],
            [r["L4_change_pct"] for r in result.replay],
            marker="o",
            facecolors="none",
            edgecolors="tab:blue",
            label="reactive, map replay (thesis 2.5.2)",
            zorder=3,
        )
    ax.axhline(-30.0, color="grey", lw=0.8, ls="--", label="-30 % L4")
    ax.axvline(5.0, color="grey", lw=0.8, ls=":", label="+5 % time")
    ax.axhline(0.0, color="black", lw=0.5)
    ax.axvline(0.0, color="black", lw=0.5)
    ax.set_xlabel("completion time vs speed limits alone (%)")
    ax.set_ylabel("L4 shock vs speed limits alone (%)")
    ax.set_title("The learned system in closed loop and in the map replay")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


__all__ = ["plot_closed_loop_tradeoff"]
