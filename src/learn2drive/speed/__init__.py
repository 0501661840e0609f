"""Speed selection (thesis ch. 2): a reactive velocity planner, learned from a human, replayed on maps.

``model`` holds the planner, ``learn`` the fit to a human driver, ``replay`` the map-based evaluation,
``experiments`` the thesis's experiments (plain result objects), ``figures`` one function per figure.
"""

from learn2drive.speed.learn import FitResult, HumanTrace, best_constant_speed, fit_to_human
from learn2drive.speed.model import PRESETS, VelocityPlanner
from learn2drive.speed.replay import Replay, Vehicle, replay

__all__ = ["FitResult", "HumanTrace", "best_constant_speed", "fit_to_human", "PRESETS", "VelocityPlanner",
           "Replay", "Vehicle", "replay"]
