"""The metrics on signals whose answers are known by hand."""

import numpy as np
import pytest

from flightstack import metrics


def test_rmse_and_max_of_vectors_and_scalars():
    assert metrics.rmse(np.array([3.0, -4.0])) == pytest.approx(np.sqrt(12.5))
    assert metrics.rmse(np.array([[3.0, 4.0], [0.0, 0.0]])) == pytest.approx(np.sqrt(12.5))
    assert metrics.max_abs(np.array([[3.0, 4.0], [1.0, 0.0]])) == 5.0


def test_step_metrics_of_a_second_order_response():
    t = np.linspace(0, 10, 10001)
    zeta, wn = 0.5, 4.0
    wd = wn * np.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    expected_overshoot = 100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))  # 16.3 %
    assert metrics.overshoot_pct(t, y, 0.0, 1.0) == pytest.approx(expected_overshoot, rel=1e-3)
    settle = metrics.settling_time_s(t, y, 0.0, 1.0, step_s=0.0)
    assert 1.5 < settle < 2.2  # ≈ 4 / (ζ ωn) = 2 s for a 2 % band
    assert metrics.overshoot_pct(t, np.minimum(t, 1.0), 0.0, 1.0) == 0.0
    # Settling is judged around the final value, not the target: a 3 cm offset is no matter.
    assert metrics.settling_time_s(t, y + 0.03, 0.0, 1.0, step_s=0.0) == pytest.approx(settle)


def test_chattering_index_counts_full_range_sweeps():
    t = np.linspace(0, 1, 101)
    sweep = np.column_stack([np.linspace(100, 1100, 101)] * 4)
    assert metrics.chattering_index(t, sweep, 100, 1100) == pytest.approx(1.0)
    assert metrics.chattering_index(t, np.full((101, 4), 500.0), 100, 1100) == 0.0


def test_high_frequency_share_separates_slow_from_fast():
    t = np.arange(0, 10, 0.004)
    slow = np.column_stack([np.sin(2 * np.pi * 1 * t)] * 4)
    fast = np.column_stack([np.sin(2 * np.pi * 40 * t)] * 4)
    assert metrics.high_frequency_share(t, slow) < 0.01
    assert metrics.high_frequency_share(t, fast) > 0.99


def test_effort_is_the_integral_of_normalised_squares():
    t = np.linspace(0, 2, 201)
    assert metrics.effort_s(t, np.full((201, 4), 550.0), 1100.0) == pytest.approx(4 * 0.25 * 2)
