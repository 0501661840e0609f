"""Small bundles written as ``learn`` writes them, for the tests of ``run`` and the closed loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learn2drive.perception.bundle import write_parts
from learn2drive.perception.part import PartLearned
from learn2drive.perception.speed import SpeedLearner, SpeedModel
from learn2drive.speed import HumanTrace, VelocityPlanner


def speed_only_bundle(folder: Path, alpha_g: float, beta_mph_s: float) -> Path:
    """A speed-only bundle of the planner (alpha_g, beta_mph_s) in the new folder ``folder``."""
    folder.mkdir()
    n = 50
    trace = HumanTrace(
        np.arange(n) * 0.1, np.arange(n) * 1.0, np.full(n, 10.0), np.zeros(n), np.full(n, 15.0)
    )
    planner = VelocityPlanner.from_thesis_units(alpha_g, beta_mph_s)
    part = PartLearned({"alpha_g": alpha_g}, {}, SpeedModel(planner, [trace], [True]))
    write_parts(
        folder,
        {"speed": (SpeedLearner(), part)},
        logs=[],
        skipped={"terrain": "no laser stream"},
        failed={},
        settings={"speed": {}},
    )
    return folder
