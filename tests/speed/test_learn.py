import numpy as np
import pytest

from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.io import MPH
from learn2drive.speed import HumanTrace, VelocityPlanner, best_constant_speed, fit_to_human
from learn2drive.speed.learn import loss, tracking_loss
from tests.speed.synthetic import rule_follower


def test_fit_recovers_a_rule_following_driver():
    human = rule_follower(alpha_g=0.3, beta_mph_s=0.8)
    fit = fit_to_human(human)
    truth_train = sum(loss(fit.train, VelocityPlanner.from_thesis_units(0.3, 0.8)))
    assert fit.train_loss <= truth_train + 1e-9  # coordinate descent found at least the truth
    assert fit.train_tracking < 0.5 and fit.test_tracking < 0.5  # mph
    assert fit.alpha_g == pytest.approx(0.3, rel=0.3)
    assert fit.test_tracking < 0.5 * fit.constant_test  # beats the best constant speed on held-out road
    assert fit.penalty == pytest.approx(fit.alpha_g / fit.beta_mph_s)
    assert fit.path[-1][2] == pytest.approx(fit.train_loss)


def test_split_is_by_route_position():
    fit = fit_to_human(rule_follower(miles=0.3), grid=3)
    assert fit.train[0].position.max() < fit.test[0].position.min()
    s = fit.summary()
    assert s["train_length_m"] == pytest.approx(s["test_length_m"], rel=0.05)


def test_psi_weights_speeding_three_times():
    tr = HumanTrace(np.arange(3.0), np.arange(3.0), np.full(3, 10.0), np.zeros(3), np.full(3, 20.0))
    fast = tracking_loss([tr], [np.full(3, 11.0)])
    slow = tracking_loss([tr], [np.full(3, 9.0)])
    assert fast == pytest.approx(3 * slow) and slow == pytest.approx(1.0 / MPH)


def test_best_constant_speed_is_the_brute_force_minimum():
    rng = np.random.default_rng(1)
    n = 400
    tr = HumanTrace(np.arange(n) * 0.1, np.cumsum(rng.uniform(0.5, 2, n)), rng.uniform(2, 25, n), np.zeros(n),
                    np.full(n, 30.0))
    c = best_constant_speed([tr])
    grid = np.linspace(2, 25, 2301)
    brute = grid[np.argmin([tracking_loss([tr], [np.full(n, g)]) for g in grid])]
    assert tracking_loss([tr], [np.full(n, c)]) <= tracking_loss([tr], [np.full(n, brute)]) + 1e-9


def test_bad_input():
    with pytest.raises(DataFormatError, match="needs two"):
        HumanTrace(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))
    with pytest.raises(ParameterError):
        fit_to_human(rule_follower(miles=0.1), train_fraction=1.0)
    with pytest.raises(ParameterError):
        fit_to_human([])
