import numpy as np
import pytest
from scipy import signal

from learn2drive.errors import ParameterError
from learn2drive.io import G
from learn2drive.shock import design
from learn2drive.speed import VelocityPlanner
from learn2drive.speed.online import LivePlanner


def test_live_planner_is_the_causal_filter_then_plan():
    rng = np.random.default_rng(5)
    n = 600
    az = G + rng.normal(0, 0.5, n)
    az[300:310] += 6.0  # a hard hit
    speed = np.full(n, 12.0)
    live = LivePlanner(VelocityPlanner.preset("race"))
    online = np.array([live.update(a, v, 15.0) for a, v in zip(az, speed)])
    taps = design("thesis", 100.0).taps
    shock = signal.lfilter(taps, 1.0, az)
    shock[: len(taps) - 1] = 0.0  # the live filter waits for a full window
    offline = VelocityPlanner.preset("race").plan(shock, speed, dt=0.01, limit=15.0)
    assert np.allclose(online, offline, rtol=0, atol=1e-9)
    assert online.min() < 15.0  # it slowed for the hit
    assert live.delay_s == pytest.approx(0.195)


def test_live_planner_refuses_a_zero_phase_filter():
    with pytest.raises(ParameterError, match="FIR"):
        LivePlanner(VelocityPlanner(), preset="iir")


def test_live_planner_drives_the_simulator():
    from learn2drive.sim import simulate

    d = simulate("mountain", 0.3, 1, lasers=0, driver=LivePlanner(VelocityPlanner.preset("race")))
    speed, limit = d["pose"]["speed"], d["speed_limit"]["speed_limit"]
    truth = d.meta["truth"]
    assert d["pose"]["distance"][-1] == pytest.approx(0.3 * 1609.344, rel=0.01)
    assert np.all(truth.speed <= limit * 1.01 + 0.05)
    assert len(speed) > 1000
