import warnings

import numpy as np
import pytest

from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.io import G
from learn2drive.shock import BandClippedWarning, FilterSpec, design, frequency_response


def db(x):
    return 20 * np.log10(x)


def test_thesis_preset_is_40_taps_with_zero_dc_and_cannot_hold_the_03hz_edge():
    bp = design("thesis", 100.0)
    assert len(bp.taps) == 40
    assert abs(bp.taps.sum()) < 1e-12  # no gravity leaks through
    r = frequency_response("thesis", 100.0)
    assert r.gravity_leak < 1e-9
    # the measured -3 dB band starts an order of magnitude above the nominal 0.3 Hz edge
    assert r.passband_hz[0] > 2.0
    assert r.gain_db_at["low_edge"] < -30
    assert r.gain_db_at["high_edge"] == pytest.approx(-6.0, abs=0.5)


def test_literal_40_tap_design_passes_gravity():
    r = frequency_response("thesis-literal", 100.0)
    assert r.gravity_leak > 0.8 * G  # 40 taps cannot reject DC: the literal design is unusable


def test_long_fir_holds_the_nominal_band():
    r = frequency_response("fir-long", 100.0)
    assert r.length > 1000
    assert r.gain_db_at["low_edge"] == pytest.approx(-6.0, abs=0.5)
    assert r.gain_db_at["1hz"] == pytest.approx(0.0, abs=0.1)
    assert r.gain_db_at["dc"] < -50
    assert r.passband_hz[0] < 0.4 and r.passband_hz[1] > 11.5


def test_iir_is_zero_phase_and_unit_gain_mid_band():
    bp = design("iir", 100.0)
    t = np.arange(3000) / 100.0
    x = np.sin(2 * np.pi * 3.0 * t)
    y = bp.apply(x + G)
    mid = slice(500, 2500)
    assert np.max(np.abs(y[mid] - x[mid])) < 0.01


def test_fir_delay_is_removed():
    bp = design("fir-long", 100.0)  # odd length: an exact whole-sample delay
    t = np.arange(4000) / 100.0
    x = np.sin(2 * np.pi * 4.0 * t)
    y = bp.apply(x)
    mid = slice(1500, 2500)
    assert np.max(np.abs(y[mid] - x[mid])) < 0.01


def test_thesis_filter_removes_gravity_without_edge_transient():
    bp = design("thesis", 100.0)
    t = np.arange(500) / 100.0
    x = G + 0.1 * t  # gravity on a slowly changing slope
    y = bp.apply(x)
    assert np.max(np.abs(y)) < 0.02


def test_band_is_clipped_below_nyquist_with_a_warning():
    with pytest.warns(BandClippedWarning, match="clipped to 0.3-4.5 Hz"):
        bp = design("thesis", 10.0)
    assert bp.clipped and bp.high_hz == pytest.approx(4.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not design("thesis", 100.0).clipped


def test_bad_parameters_raise_before_work():
    with pytest.raises(ParameterError, match="unknown shock filter preset"):
        design("nope", 100.0)
    with pytest.raises(ParameterError, match="cannot carry"):
        design("thesis", 0.5)
    with pytest.raises(ParameterError):
        FilterSpec("fir", 12.0, 0.3)
    with pytest.raises(ParameterError):
        design("thesis", float("nan"))


def test_segment_shorter_than_filter_is_refused():
    with pytest.raises(DataFormatError, match="fewer than the filter needs"):
        design("thesis", 100.0).apply(np.zeros(39), source="imu z")
