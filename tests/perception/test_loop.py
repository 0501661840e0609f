"""Closed loop (``learn2drive sim --driver BUNDLE``): a bundle's commands drive the simulated car.

The stepped world gives the drive ``simulate`` gives for the same commands; a bundle that never
slows drives as the open-loop simulation at that speed; the car's speed follows the command within
the vehicle's limits and the command never exceeds the speed limit; the same seed gives the same
drive; the loop's commands are what ``learn2drive run`` computes on the drive it recorded."""

from __future__ import annotations

import json

import numpy as np
import pytest

from learn2drive.io import MPH, FrameStream, TimeSeries
from learn2drive.perception.loop import ClosedLoop, drive_and_score
from learn2drive.perception.run import Perception
from learn2drive.sim import LaserConfig, LiveSim, PoseErrorConfig, simulate
from learn2drive.speed import Vehicle
from tests.badinput.harness import assert_refused, run
from tests.perception.bundles import speed_only_bundle

#: A small laser (31 beams at 3 degrees) so that casting stays cheap.
SMALL_LASER = (LaserConfig(beams=31, resolution_deg=3.0),)


@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    root = tmp_path_factory.mktemp("loop")
    return {
        # never slows: alpha so large that no shock reaches it
        "constant": speed_only_bundle(root / "constant", 1e6, 1.0),
        "race": speed_only_bundle(root / "race", 0.05, 1.0),
    }


def _same_streams(a, b) -> None:
    assert list(a.streams) == list(b.streams)
    for name in a.streams:
        sa, sb = a[name], b[name]
        assert np.array_equal(sa.t, sb.t), name
        if isinstance(sa, TimeSeries):
            assert sa.fields.keys() == sb.fields.keys(), name
            for f in sa.fields:
                assert np.array_equal(sa[f], sb[f]), (name, f)
        else:
            assert isinstance(sb, FrameStream)
            for i in range(len(sa.t)):
                assert np.array_equal(sa[i].xyz, sb[i].xyz), (name, i)
                assert np.array_equal(sa[i].t, sb[i].t), (name, i)
    ta, tb = a.meta["truth"], b.meta["truth"]
    for f in ("position", "speed", "distance", "shock", "command", "wheel_contact"):
        assert np.array_equal(getattr(ta, f), getattr(tb, f)), f


def test_the_stepped_world_gives_simulates_drive_for_the_same_commands():
    """Vehicle, IMU, wheel speed, limits and laser scans, bit for bit (a perfect pose estimate:
    simulate draws its errors for the whole drive at once)."""
    pe = PoseErrorConfig.none()

    def command(state):
        return min(state.speed_limit, 4.0 + 0.5 * state.t)

    want = simulate("mountain", 0.012, 4, driver=command, lasers=SMALL_LASER, pose_error=pe)
    world = LiveSim("mountain", 0.012, 4, lasers=SMALL_LASER, pose_error=pe)
    scans = 0
    while True:
        messages = world.sense()
        scans += sum(m[1] == "laser" for m in messages)
        if world.finished:
            break
        world.advance(min(messages[-3][2]["speed_limit"], 4.0 + 0.5 * world.t))
    got = world.drive()
    _same_streams(want, got)
    assert 0 < scans <= len(got["laser"].t)


def test_a_bundle_that_never_slows_drives_as_the_open_loop_simulation_at_that_speed(bundles):
    loop = ClosedLoop(Perception.load(bundles["constant"]), "flat", 0.03, 2, system="reactive")
    loop.run()
    got = loop.drive()
    cmd = loop.commands[:-1]
    assert np.all(cmd == cmd[0]) and cmd[0] == pytest.approx(25 * MPH)
    want = simulate("flat", 0.03, 2, driver=lambda s: s.speed_limit, lasers=0)
    for name in ("imu", "wheel_speed", "speed_limit"):
        for f in want[name].fields:
            assert np.array_equal(want[name][f], got[name][f]), (name, f)
    for f in ("position", "rpy", "speed", "distance", "shock", "command"):
        assert np.array_equal(getattr(want.meta["truth"], f), getattr(got.meta["truth"], f)), f


@pytest.fixture(scope="module")
def race_loop(bundles):
    loop = ClosedLoop(Perception.load(bundles["race"]), "mountain", 0.06, 5, system="reactive")
    return loop.run(), loop.drive()


def test_the_car_follows_the_command_within_the_vehicles_limits_and_never_above_the_limit(
    race_loop,
):
    loop, drive = race_loop
    truth = drive.meta["truth"]
    limit = drive["speed_limit"]["speed_limit"]
    cmd = loop.commands[:-1]
    assert np.all(cmd <= limit[:-1])
    assert np.mean(cmd < limit[:-1] - 0.1) > 0.05  # the planner did slow
    vehicle = Vehicle()
    dv = np.diff(truth.speed)
    assert np.all(dv <= vehicle.up + 1e-12) and np.all(dv >= -vehicle.down - 1e-12)
    # the speed moves toward the command by as much as the controller allows
    v = truth.speed[:-1]
    want = np.clip(np.maximum(cmd, 1.0 * MPH) - v, -vehicle.down, vehicle.up)
    assert np.allclose(dv, want, atol=1e-9)
    assert np.all(truth.speed <= np.maximum(limit, np.r_[truth.speed[0], truth.speed[:-1]]) + 1e-9)


def test_the_loops_commands_are_what_run_computes_on_the_drive_it_recorded(bundles, race_loop):
    loop, drive = race_loop
    offline = Perception.load(bundles["race"])
    reactive = [o.value for o in offline.run(drive) if o.topic == "/perception/speed/reactive"]
    assert np.array_equal(np.asarray(reactive[:-1]), loop.commands[:-1])


@pytest.mark.slow
def test_the_same_seed_gives_the_same_drive_and_another_seed_another(bundles, race_loop):
    loop, drive = race_loop
    again = ClosedLoop(Perception.load(bundles["race"]), "mountain", 0.06, 5, system="reactive")
    again.run()
    assert np.array_equal(again.commands, loop.commands, equal_nan=True)
    assert np.array_equal(again.drive()["imu"]["accel"], drive["imu"]["accel"])
    other = ClosedLoop(Perception.load(bundles["race"]), "mountain", 0.06, 6, system="reactive")
    other.run()
    assert not np.array_equal(other.drive()["imu"]["accel"][:100], drive["imu"]["accel"][:100])


@pytest.mark.slow
def test_the_planner_cuts_shock_against_limits_alone_in_the_loop(bundles):
    p = Perception.load(bundles["race"])
    base = drive_and_score(None, "rough", 0.05, 3, "limits")
    mine = drive_and_score(p, "rough", 0.05, 3, "reactive")
    assert base.below_limit_fraction == 0.0 < mine.below_limit_fraction
    assert mine.time_s > base.time_s and mine.l4 < base.l4


def test_sim_driver_bundle_writes_the_drive_and_the_result(bundles, tmp_path):
    out = tmp_path / "loop.mcap"
    argv = ["sim", "--route", "flat", "--miles", "0.01", "--lasers", "0", "--seed", "3"]
    outcome = run([*argv, "--driver", str(bundles["race"]), "-o", str(out)])
    assert outcome.code == 0, outcome.describe()
    doc = json.loads(out.with_suffix(".json").read_text())
    assert doc["system"] == "reactive"  # auto: the bundle has no terrain part
    assert doc["score"]["distance_m"] >= 0.01 * 1609.344
    assert out.stat().st_size > 0


def test_sim_driver_refuses_a_missing_bundle_and_proactive_without_terrain(bundles, tmp_path):
    out = tmp_path / "x.mcap"
    missing = tmp_path / "no-such-bundle"
    outcome = run(["sim", "--miles", "0.01", "--driver", str(missing), "-o", str(out)])
    assert_refused(outcome, missing)
    argv = ["sim", "--miles", "0.01", "--driver", str(bundles["race"]), "-o", str(out)]
    outcome = run([*argv, "--system", "proactive"])
    assert outcome.code == 2 and "terrain part" in outcome.stderr, outcome.describe()
    assert not out.exists()
