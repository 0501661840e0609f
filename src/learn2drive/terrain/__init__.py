"""Self-supervised terrain roughness (thesis ch. 3): IMU shock labels laser patches, a pairwise
polynomial classifier learns from them, and a proactive planner slows before predicted rough ground.

``labelling`` (label_drive -> TerrainDataset), ``classifier`` (eqs. 3.3-3.5, the 3.7 fit; numba kernel in
``_kernel``), ``baseline`` (Stanley's z-difference test), ``modelfile`` (both as JSON files), ``proactive``
(slow before predicted-rugged patches), ``online`` (learning while driving), ``experiments`` (figs 3.3, 3.5, 3.6, online) and
``figures``; ``learn2drive terrain ...`` on the command line.
"""

from learn2drive.terrain.baseline import ZDifferenceClassifier
from learn2drive.terrain.classifier import (
    PARAM_NAMES,
    RoughnessClassifier,
    best_threshold,
    signed_power,
    thesis_objective,
    thesis_scorer,
)
from learn2drive.terrain.dataset import THESIS_POSITIVE_THRESHOLD, TerrainDataset, g_per_mph
from learn2drive.terrain.labelling import LABEL_FILTER, THESIS_LABELS, LabelConfig, label_drive
from learn2drive.terrain.modelfile import load_model, save_model
from learn2drive.terrain.online import OnlineRoughnessLearner
from learn2drive.terrain.proactive import predicted_roughness, proactive_cap, replay_proactive

__all__ = ["LABEL_FILTER", "PARAM_NAMES", "THESIS_LABELS", "THESIS_POSITIVE_THRESHOLD", "LabelConfig",
           "OnlineRoughnessLearner", "RoughnessClassifier", "TerrainDataset", "ZDifferenceClassifier",
           "best_threshold", "g_per_mph", "label_drive", "load_model", "predicted_roughness", "proactive_cap",
           "replay_proactive", "save_model", "signed_power", "thesis_objective", "thesis_scorer"]
