import dataclasses
import json

import numpy as np
import pytest

from learn2drive.cli import main
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.io import MPH, Drive
from learn2drive.speed import VelocityPlanner
from learn2drive.speed import experiments as ex


@pytest.fixture(scope="module")
def roads():
    """Half-mile simulated routes with the human driver (fast)."""
    return {
        r: ex.road_from_drive(ex.load_drive(f"sim:{r}", miles=0.5, seed=2))
        for r in ("easy", "mountain")
    }


def test_filter_response_covers_both_rates():
    res = ex.filter_response()
    rows = {(r["preset"], r["fs_hz"]): r for r in res.rows()}
    assert rows[("thesis", 10.0)]["band_hz"][1] == pytest.approx(4.5)
    assert rows[("thesis", 100.0)]["band_hz"] == [0.3, 12.0]
    assert rows[("thesis-literal", 100.0)]["gravity_leak_m_s2"] > 8.0


def test_road_from_a_simulated_drive(roads):
    r = roads["mountain"]
    assert r.map is not None and (np.diff(r.map.position) > 0).all()
    assert r.map.limit is not None and (r.map.limit > 0).all()
    assert len(r.trace) == len(r.shock) and r.trace.length == pytest.approx(
        0.5 * 1609.344, rel=0.02
    )


def test_fit_experiment_beats_the_thesis_pair_on_its_training_part(roads):
    res = ex.fit_experiment(roads["mountain"], grid=5)
    f = res.fit
    assert f.train_loss <= f.race_train + 1e-9
    c = res.curves[0]
    assert len(c["plan"]) == len(c["human"]) and 0 < c["cut"] < len(c["plan"])
    assert np.all(c["plan"] <= c["limit"] + 1e-12)
    assert {r["planner"].split()[0] for r in res.rows()} == {"learned", "race", "constant", "speed"}


def test_planner_never_feels_more_shock_than_limits_alone(roads):
    for name, road in roads.items():
        e = ex.events(road.map, VelocityPlanner.preset("race"), miles=(0.0, 0.5), name=name)
        assert len(e.limits_g) == len(e.planner_g) > 50
        assert np.all(e.planner_g <= e.limits_g + 1e-12)


def test_where_slowed_and_table(roads):
    m = roads["mountain"].map
    s = ex.where_slowed(m, VelocityPlanner.preset("race"), name="mountain")
    assert 0 <= s.planner_fraction <= 1 and np.all(s.max_cut_mph >= 0)
    assert np.all(s.max_cut_mph <= m.limit.max() / MPH)
    rows = ex.route_table(
        {k: v.map for k, v in roads.items()}, {"race": VelocityPlanner.preset("race")}
    )
    base = [r for r in rows if r.planner == "limits alone"]
    assert len(rows) == 4 and all(r.time_ratio == 1 and r.l4_ratio == 1 for r in base)
    for r in rows:  # slowing never makes the route faster nor rougher
        assert r.time_ratio >= 1 - 1e-12 and r.l4_ratio <= 1 + 1e-12


def test_tradeoff_curves(roads):
    maps = {k: v.map for k, v in roads.items()}
    res = ex.tradeoff(
        maps, betas_mph_s=np.geomspace(0.1, 10, 5), learned=VelocityPlanner.preset("race")
    )
    for name, (times, shocks) in res.curves.items():
        assert times.shape == shocks.shape == (5,)
        assert np.all(times >= 1 - 1e-12) and np.all(shocks <= 1 + 1e-12)
        assert res.learned[name].planner == "learned"


def test_least_l4_within_a_time_budget_is_read_off_the_curve():
    curves = {"r": (np.array([1.01, 1.03, 1.06, 1.2]), np.array([0.9, 0.4, 0.2, 0.1]))}
    res = ex.TradeoffResult(0.25, np.array([8.0, 4.0, 2.0, 1.0]), curves, {})
    assert res.least_l4_within("r", 0.05) == 0.4  # the 1.06 and 1.2 points cost too much time
    assert res.least_l4_within("r", 0.25) == 0.1
    assert np.isnan(res.least_l4_within("r", 0.0))  # no beta is free


def test_real_data_on_a_few_drives(shared_data, tmp_path):
    """comma2k19 at its own ~104 Hz and three KITTI drives at 10 Hz, linked (not copied) into a
    folder."""
    kitti = tmp_path / "imu" / "kitti_oxts"
    kitti.mkdir(parents=True)
    for name in (
        "2011_09_26_drive_0001_oxts",
        "2011_09_26_drive_0005_oxts",
        "2011_09_26_drive_0048_oxts",
    ):
        (kitti / name).symlink_to(shared_data / "imu" / "kitti_oxts" / name)
    (tmp_path / "imu" / "comma2k19").symlink_to(shared_data / "imu" / "comma2k19")
    res = ex.real_data(tmp_path)
    assert res.comma is not None and not res.comma["band_clipped"] and res.comma["fs_hz"] > 100
    assert len(res.kitti) + len(res.skipped) == 3
    assert any(
        "fewer than the shock filter needs" in s for s in res.skipped
    )  # drive 0048: 22 packets
    assert all(
        k["band_clipped"] and k["band_hz"][1] == pytest.approx(4.5, abs=0.01) for k in res.kitti
    )
    assert res.fit is not None and res.fit.fit.train_loss <= res.fit.fit.race_train + 1e-9


def test_cli_filter_response_writes_png_and_json(tmp_path, capsys):
    assert main(["speed", "filter-response", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "thesis-literal" in out and "gravity_leak" in out
    data = json.loads((tmp_path / "filter_response.json").read_text())
    assert len(data["filters"]) == 8 and (tmp_path / "filter_response.png").stat().st_size > 10_000


def test_cli_fit_on_a_short_simulated_route(tmp_path, capsys):
    assert (
        main(["speed", "fit", "--drive", "sim:easy", "--miles", "0.3", "--out", str(tmp_path)]) == 0
    )
    assert "learned (" in capsys.readouterr().out
    data = json.loads((tmp_path / "fig_2_3_fit.json").read_text())
    assert data["fit"]["alpha_g"] > 0 and (tmp_path / "fig_2_3_fit.png").exists()


def test_cli_bad_drive_is_one_clear_line(tmp_path, capsys):
    assert main(["speed", "fit", "--drive", str(tmp_path / "nope"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "Traceback" not in err


def test_cli_tradeoff_prints_the_route_table(tmp_path, capsys):
    argv = [
        "speed",
        "tradeoff",
        "--miles",
        "0.3",
        "--betas",
        "3",
        "--routes",
        "easy",
        "mountain",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert (
        "L4_change_%" in out
        and "limits alone" in out
        and "fig. 2.7 sweep: 2 routes x 3 beta values" in out
    )
    data = json.loads((tmp_path / "fig_2_7_tradeoff.json").read_text())
    assert {r["route"] for r in data["rows"]} == {"easy", "mountain"}
    assert (tmp_path / "fig_2_7_tradeoff.png").exists()


def test_human_driving_on_the_pothole_trips(shared_data, tmp_path):
    """The phone trips alone (linked, not copied): every marked hit counted, ratios per lag."""
    (tmp_path / "imu").mkdir()
    (tmp_path / "imu" / "potholes_pittsburgh").symlink_to(
        shared_data / "imu" / "potholes_pittsburgh"
    )
    res = ex.human_driving(tmp_path)
    assert res.hits == 96 and 0 < res.clusters < res.hits and res.kitti_drives == 0
    n = len(res.lags_s)
    for ratios in (res.after_hit, res.after_control, res.approach, res.approach_control):
        assert ratios.shape == (n,) and np.isfinite(ratios).all() and (ratios > 0).all()
    # these city drivers hit potholes faster than they usually drive, and do not slow after them
    assert res.hit_speed_ratio > 1.0 and res.after_hit[-1] > res.after_control[-1] - 0.1
    assert 0 < res.accel_p50_mph_s < res.accel_p90_mph_s
    json.dumps(res.summary())
    with pytest.raises(DataFormatError, match="no pothole trip"):
        ex.human_driving(tmp_path / "imu")


def test_rugged_by_kind_measures_what_the_calibrated_human_expects():
    from learn2drive.sim import ROUTES, simulate
    from learn2drive.sim.driver import HUMANS

    route = dataclasses.replace(ROUTES["rough"], zones_per_mile=10.0)
    res = ex.rugged_by_kind(simulate(route, 0.5, 1, driver="limit", lasers=0))
    got = dict(zip(res.kinds, res.peak_g_per_mph))
    want = dict(zip(res.kinds, HUMANS["calibrated"].rugged_g_per_mph))
    assert sum(res.stretches) > 5
    # potholes hit hardest; every kind within a factor 3 of the table the human uses (a
    # stretch's peak depends on whether a wheel meets its worst feature: a few stretches vary)
    assert got["potholes"] == max(got.values())
    for kind, n in zip(res.kinds, res.stretches):
        if n:
            assert want[kind] / 3 < got[kind] < 3 * want[kind], kind
    with pytest.raises(ParameterError, match="ground truth"):
        ex.rugged_by_kind(Drive("no truth"))
