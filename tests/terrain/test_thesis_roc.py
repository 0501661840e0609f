"""The ROC done-when of issue #5 on the thesis's 10-mile stretches (slow: simulates and labels 20 miles
and fits three models from four restarts each: 10 min on 2 shared cores at load ~4).

The settings of :data:`~learn2drive.terrain.experiments.THESIS_EXPERIMENT` were chosen on train seed
11 and validation seeds 13 and 15; test seed 12 was scored once, afterwards (numbers in the xfail).

Measured since, each trial declared before it ran (logs in the session notes), none made the default:
- laser-to-pose time jitter per scan (6 ms) and attitude jitter per scan (5 / 20 ms): fail on
  validation seeds 13 and 15 (ours falls below the closest laser from ~5 % FPR on);
- Stanley's five lasers (``--lasers 5``, nothing else changed): pass on validation 13 and 15 and on fresh
  test seed 17; fail on fresh test seed 16 by one event each at FPR 0 (all lasers 0.003 vs 0.000) and 1 %
  (closest laser 0.424 vs 0.420), above both from 2 to 20 %; AUROC 0.900 vs 0.839 (closest laser).
  Five lasers take ~2.3x the simulation and ~4.3x the fit (this test would run ~30 min).
- five lasers with the restarts averaged (mean of each restart's score standardised by its mu and its
  training median absolute deviation), for all three models: all four restarts fail validation seed 15
  (one event at 8 % FPR); only those whose training ROC area is at least the mean (rule chosen after
  seeing 13 and 15) pass 13, 15 and fresh test seed 18, and fail fresh test seed 19: below the closest
  laser from 6 to 20 % (10 %: 0.812 vs 0.861 of 101 positives), AUROC 0.918 vs 0.925 -- a mid-range
  shortfall, not a tail event. Test seeds 12, 14, 16-19 have all been looked at.
"""

from __future__ import annotations

import numpy as np
import pytest

from learn2drive.terrain import experiments as ex

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def roc():
    return ex.thesis_roc(ex.THESIS_EXPERIMENT)


def test_the_stretches_are_the_thesis_size(roc):
    # thesis 3.8: 11,470 / 13,325 events on 10 miles, 0.36 % / 0.44 % of them >= 0.02 G/mph
    assert 9_000 < roc.n_train < 14_000 and 9_000 < roc.n_test < 14_000
    assert roc.n_train_positive >= 100 and roc.n_test_positive >= 100


@pytest.mark.xfail(strict=True, reason=(
    "measured on test seed 12 (194 positives of 10,721 events): the self-supervised ROC and the closest "
    "laser's tie within a few events -- TPR at FPR 0 / 1 / 2 / 5 / 10 / 20 %: 0.010 / 0.593 / 0.722 / "
    "0.778 / 0.794 / 0.830 against 0.015 / 0.577 / 0.701 / 0.773 / 0.799 / 0.835; below or equal at 0, "
    "3, 4 and 6-20 %; AUROC 0.902 vs 0.885 (all lasers 0.639). Validation seed 15 failed in every "
    "setting tried (seed 13 held); test seed 14 holds, by one event at 3-7 % and tied at 0. In the "
    "simulator the pose error is a slow random walk independent of the vehicle's motion, so one "
    "laser's z difference is already close to the best detector"))
def test_self_supervised_roc_above_both_baselines_for_fpr_0_to_20_percent(roc):
    grid = roc.FPR_GRID
    rows = {name: " ".join(f"{v:.3f}" for v in tpr) for name, tpr in roc.tpr_at_fpr.items()}
    assert roc.wins_everywhere(), f"TPR at FPR {np.round(grid, 2).tolist()}: {rows}"
