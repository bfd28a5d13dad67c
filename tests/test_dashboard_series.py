"""Curves-tab series tools: TensorBoard's debiased EMA and min/max bucket downsampling."""

import numpy as np

from dashboard.series import align, ema, minmax_indices


def test_ema_is_debiased_and_matches_tensorboard():
    np.testing.assert_allclose(ema(np.full(10, 3.0), 0.9), 3.0)  # no pull towards 0 at the start
    values = np.array([1.0, 2.0, np.nan, 4.0])
    w, last, expect = 0.6, 0.0, []
    for n, v in enumerate([1.0, 2.0, 4.0], start=1):
        last = last * w + (1 - w) * v
        expect.append(last / (1 - w**n))
    out = ema(values, w)
    np.testing.assert_allclose(out[[0, 1, 3]], expect)
    assert np.isnan(out[2])
    np.testing.assert_array_equal(ema(values, 0.0)[[0, 1, 3]], [1.0, 2.0, 4.0])


def test_minmax_downsampling_keeps_spikes_and_ends():
    y = np.zeros(100_000)
    y[12_345], y[70_001] = 50.0, -7.0
    keep = minmax_indices(y, 1000)
    assert len(keep) <= 1002
    assert {0, 12_345, 70_001, 99_999} <= set(keep.tolist())
    assert np.all(np.diff(keep) > 0)
    np.testing.assert_array_equal(minmax_indices(y[:10], 1000), np.arange(10))


def test_align_puts_series_on_one_sorted_axis():
    x, cols = align([(np.array([0.0, 2.0]), np.array([1.0, 3.0])),
                     (np.array([1.0]), np.array([5.0]))])
    np.testing.assert_array_equal(x, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(cols[0][[0, 2]], [1.0, 3.0])
    assert np.isnan(cols[0][1]) and cols[1][1] == 5.0
