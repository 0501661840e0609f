"""Self-supervised terrain roughness (thesis ch. 3): IMU shock labels laser patches, a pairwise
polynomial classifier learns from them, and a proactive planner slows before predicted rough ground."""

from learn2drive.terrain.baseline import ZDifferenceClassifier
from learn2drive.terrain.classifier import PARAM_NAMES, RoughnessClassifier, best_threshold, signed_power
from learn2drive.terrain.dataset import THESIS_POSITIVE_THRESHOLD, TerrainDataset, g_per_mph

__all__ = ["PARAM_NAMES", "THESIS_POSITIVE_THRESHOLD", "RoughnessClassifier", "TerrainDataset",
           "ZDifferenceClassifier", "best_threshold", "g_per_mph", "signed_power"]
