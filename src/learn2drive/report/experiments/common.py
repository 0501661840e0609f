"""Shared by the experiment wiring: figure saving and simulated drives memoised for one run."""

from __future__ import annotations

import functools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def save(fig, folder: Path, name: str) -> str:
    """Write ``fig`` as ``folder/name.png`` (no software stamp, so the same figure gives the same
    bytes) and close it; returns the file name relative to ``folder``."""
    fname = f"{name}.png"
    fig.savefig(folder / fname, dpi=100, metadata={"Software": None})
    plt.close(fig)
    return fname


@functools.lru_cache(maxsize=8)
def sim_drive(route: str, miles: float, seed: int, lasers: int | None = 0):
    """One simulated drive with the human driver, memoised for the run (callers must not modify it)."""
    from learn2drive.sim import simulate

    return simulate(route, miles, seed, driver="human", lasers=lasers)
