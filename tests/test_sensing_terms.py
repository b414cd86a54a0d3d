"""The sensing terms measured on the real firmware (issue 17): the autopilot's main-loop
grid, a per-channel lag of the truth, a constant bias (sim_bridge/sensing.py)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.fidelity import ChannelNoise, Sensing, load_fidelity
from sim_bridge.sensing import StateEstimate, sample_ticks
from usv_companion.config.loader import ConfigError, from_mapping
from usv_companion.core.xp import FLOAT, NUMPY

DT = 0.01


def _delivered(est: StateEstimate, n: int, z_of_k) -> list[tuple[int, tuple[float, ...]]]:
    out = []
    for k in range(n):
        if est.step(k, z_of_k(k)):
            out.append((k, tuple(float(c) for c in est.state)))
    return out


def test_forty_hertz_on_a_fifty_hertz_loop_sends_four_of_five_loop_ticks():
    """As measured on ArduPilot: 40 Hz, intervals 20-20-20-40 ms, only on loop ticks."""
    est = StateEstimate(Sensing(True, rate_hz=40.0, loop_rate_hz=50.0), 1, False, DT, FLOAT)
    got = [k for k, _ in _delivered(est, 1000, lambda k: (0.0,) * 13)]
    assert len(got) == 400  # 10 s
    assert all(k % 2 == 0 for k in got)  # the 50 Hz loop's ticks on the 100 Hz grid
    gaps = list(np.diff(got))
    assert sorted(set(gaps)) == [2, 4]
    assert gaps.count(4) == pytest.approx(len(gaps) / 4, abs=1)
    # without the loop grid the same rate falls on other ticks (20-30 ms apart)
    assert sample_ticks(40.0, DT, 1000) != sample_ticks(40.0, DT, 1000, 50.0)


def test_channel_lag_takes_the_truth_that_many_ticks_earlier():
    s = Sensing(True, rate_hz=50.0, yaw_rate=ChannelNoise(lag_s=0.05),
                position=ChannelNoise(lag_s=0.02))
    est = StateEstimate(s, 1, False, DT, FLOAT)
    rows = _delivered(est, 300, lambda k: (float(k), float(k), float(k), float(k), float(k),
                                           float(k)) + (0.0,) * 7)
    for k, (x, y, psi, u, v, r) in rows:
        assert (x, y) == (max(k - 2, 0), max(k - 2, 0))
        assert (psi, u, v) == (k, k, k)
        assert r == max(k - 5, 0)


def test_the_estimators_start_up_lag_holds_for_onset_s_then_the_steady_lag():
    """EKF3's velocity behind the truth for the first seconds after engaging (measured)."""
    s = Sensing(True, rate_hz=50.0, onset_s=1.0, velocity=ChannelNoise(lag_s=0.0, onset_lag_s=0.2),
                yaw_rate=ChannelNoise(lag_s=0.05))
    est = StateEstimate(s, 1, False, DT, FLOAT)
    rows = _delivered(est, 300, lambda k: (float(k),) * 6 + (0.0,) * 7)
    assert len(rows) == 150
    for k, (x, _, _, u, v, r) in rows:
        assert x == k
        assert r == max(k - 5, 0)  # no onset_lag_s: its lag_s throughout
        assert (u, v) == ((max(k - 20, 0),) * 2 if k < 100 else (k, k))


def test_bias_is_added_to_its_channel_only():
    s = Sensing(True, rate_hz=50.0, heading=ChannelNoise(bias=0.0165))
    est = StateEstimate(s, 1, False, DT, FLOAT)
    rows = _delivered(est, 100, lambda k: (1.0,) * 13)
    assert rows and all(st == (1.0, 1.0, 1.0165, 1.0, 1.0, 1.0) for _, st in rows)


def test_a_batch_vehicle_measures_what_it_measures_alone():
    """Lag, bias and noise together: one implementation for float runs and batches."""
    s = load_fidelity("field").sensing
    rng = np.random.default_rng(3)
    truth = rng.normal(size=(400, 13, 2))
    single = StateEstimate(s, 8, False, DT, FLOAT)
    batch = StateEstimate(s, [5, 8], True, DT, NUMPY)
    for k in range(400):
        a = single.step(k, tuple(truth[k, :, 1]))
        b = batch.step(k, truth[k].copy())
        assert a == b
        if a:
            assert np.allclose(batch.block[:, 1], np.asarray(single.state), rtol=0, atol=1e-12)


def test_loop_rate_below_the_stream_rate_is_refused_by_name():
    with pytest.raises(ConfigError, match="loop_rate_hz"):
        from_mapping(Sensing, {"enabled": True, "rate_hz": 40.0, "loop_rate_hz": 30.0}, "s")
    with pytest.raises(ConfigError, match="lag_s"):
        from_mapping(ChannelNoise, {"lag_s": -0.1}, "c")
    with pytest.raises(ConfigError, match="onset_lag_s"):
        from_mapping(ChannelNoise, {"onset_lag_s": 2.0}, "c")
    with pytest.raises(ConfigError, match="onset_s"):
        from_mapping(Sensing, {"enabled": True, "onset_s": -1.0}, "s")


def test_ideal_is_untouched():
    ideal = load_fidelity("ideal").sensing
    assert not ideal.enabled
    est = StateEstimate(ideal, 1, False, DT, FLOAT)
    rows = _delivered(est, 10, lambda k: (float(k),) * 13)
    assert [k for k, _ in rows] == list(range(10))
    assert all(st == (float(k),) * 6 for k, st in rows)
