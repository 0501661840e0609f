"""The thesis's own numbers, to set beside ours (Stavens 2011; section, figure or table given with
each).

Ranges in the text ("50 % to 80 %") are kept as their two ends. Keys are the metric names the
experiments report.
"""

from __future__ import annotations

from learn2drive.report.registry import Reference

R = Reference

#: The thesis's band, beside the band its literal design (40 taps at 100 Hz) measurably passes.
SHOCK_FILTER = {
    "band_low_hz": R("pass band, lower edge", 0.3, "Hz", "sec. 2.4.1"),
    "band_high_hz": R("pass band, upper edge", 12.0, "Hz", "sec. 2.4.1"),
}

SPEED_FIT = {
    "alpha_g": R("learned alpha (shock threshold)", 0.27, "G", "sec. 2.4.3"),
    "beta_mph_s": R("learned beta (re-acceleration)", 0.909, "mph/s", "sec. 2.4.3"),
    "route_miles": R("human drive used for learning", 1.91, "mi", "sec. 2.4.3"),
}

SPEED_RACE = {
    "planner_fraction_pct": R(
        "share of the route where the planner set the speed", 17.6, "%", "Fig. 2.6"
    ),
    "shock_reduction_pct": R("shock reduction in the race", 52.0, "%", "sec. 2.6"),
}

SPEED_TRADEOFF = {
    "curve_reduction_within_5pct_min_pct": R(
        "shock reduction at most +5 % time on the curve, least of the hard routes",
        50.0,
        "% (lower bound)",
        "Fig. 2.7",
    ),
    "shock_reduction_min_pct": R(
        "shock reduction at the learned pair, least of the routes", 50.0, "%", "Fig. 2.7"
    ),
    "shock_reduction_max_pct": R(
        "shock reduction at the learned pair, most of the routes", 80.0, "%", "Fig. 2.7"
    ),
    "time_increase_min_pct": R(
        "completion-time increase, least of the routes", 2.5, "%", "Fig. 2.7"
    ),
    "time_increase_max_pct": R(
        "completion-time increase, most of the routes", 5.0, "%", "Fig. 2.7"
    ),
}

SPEED_ABOVE_ALPHA = {
    "above_alpha_pct": R(
        "readings above alpha, speed limits alone", 0.3, "% (upper bound)", "sec. 2.5.2"
    ),
}

TERRAIN_LABELS = {
    "positive_threshold_g_per_mph": R("rugged event threshold", 0.02, "G/mph", "sec. 3.8"),
    "train_positive_pct": R("rugged share of training events", 0.36, "%", "sec. 3.8"),
    "test_positive_pct": R("rugged share of test events", 0.44, "%", "sec. 3.8"),
}

TERRAIN_ROC = {
    "train_positive_pct": TERRAIN_LABELS["train_positive_pct"],
    "test_positive_pct": TERRAIN_LABELS["test_positive_pct"],
    "self_supervised_wins_fp_0_20": R(
        "self-supervised above both z-difference baselines for FPR 0-20 %", 1, "1 = yes", "Fig. 3.5"
    ),
    "self_supervised_not_below_band_fp_0_20": R(
        "no z-difference baseline above it beyond the 95 % bootstrap band over events",
        1,
        "1 = yes",
        "Fig. 3.5",
    ),
}

TERRAIN_PROACTIVE = {
    "max_shock_reduction_pct": R(
        "largest shock reduction vs reactive at equal time", 50.0, "%", "Fig. 3.6"
    ),
}

#: Table 4.1: learned HOG parameters (None: "none" in the thesis).
HOG_TABLE = {
    "cars": {
        "win_size": 32,
        "block_size": 32,
        "block_stride": 10,
        "cell_size": 16,
        "aperture": 1,
        "sigma": None,
        "l2_threshold": 0.61,
        "gamma_correction": False,
    },
    "surgical": {
        "win_size": 12,
        "block_size": 12,
        "block_stride": 4,
        "cell_size": 6,
        "aperture": 1,
        "sigma": 5,
        "l2_threshold": 0.51,
        "gamma_correction": False,
    },
}

FEATURES_HOG = {
    f"{domain}_{k}": R(f"{domain}: {k.replace('_', ' ')}", v, "", "Table 4.1")
    for domain, row in HOG_TABLE.items()
    for k, v in row.items()
    if isinstance(v, (int, float)) and not isinstance(v, bool)
}

FEATURES_TASKS = {
    "correspondence_chance": R("20-way correspondence, chance", 0.05, "accuracy", "sec. 4.6.3"),
    "cars_chance": R("car / non-car, chance", 0.5, "accuracy", "sec. 4.6.3"),
    "trials": R("random trials per point", 10, "", "sec. 4.6.1"),
}

FEATURES_ROTATION = {
    "trials": R("images rotated", 18, "", "Fig. 4.9"),
    "step_deg": R("rotation step", 10, "deg", "Fig. 4.9"),
}

#: Table 5.1 (20,000 training examples): car, non-car and mean accuracy, in %.
TABLE_5_1 = [
    ("Laser [84]", "laser", 92.19, 97.22, 94.71),
    ("Camera, cubic SVM, K = 5000", "cubic_k5000", 89.05, 95.88, 92.47),
    ("Camera, cubic SVM, K = 1000", "cubic_k1000", 88.68, 95.28, 91.98),
    ("Camera, [49] sparse coding, cubic SVM, K = 5000", "sparse_k5000", 82.71, 89.89, 86.30),
    ("Camera, random forest, K = 1000", "forest_k1000", 78.98, 87.28, 83.13),
    ("Camera, kNN, K = 1000", "knn_k1000", 73.26, 86.69, 79.98),
    ("Camera, linear SVM, K = 100", "linear_k100", 80.85, 87.23, 84.04),
]

CAMERA_TABLE = {
    f"{key}_{cls}": R(f"{label}: {cls.replace('noncar', 'non-car')} accuracy", v, "%", "Table 5.1")
    for label, key, car, noncar, mean in TABLE_5_1
    for cls, v in (("car", car), ("noncar", noncar), ("mean", mean))
}

CAMERA_SCALE = {
    "train_examples": R("training examples in Table 5.1", 20000, "", "Table 5.1"),
    "test_cars": R("hand-labelled test cars", 930, "", "sec. 5.6.3"),
    "test_noncars": R("test non-car windows", 20734, "", "sec. 5.6.3"),
    "train_seconds_cubic_k5000": R(
        "cubic SVM training time, 20,000 examples, K = 5000", 22528.5, "s", "sec. 5.6.4"
    ),
}
