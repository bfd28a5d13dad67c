"""Series tools for the Curves tab: TensorBoard's debiased EMA and min/max bucket downsampling."""

from __future__ import annotations

import numpy as np


def ema(values: np.ndarray, weight: float) -> np.ndarray:
    """TensorBoard-style debiased exponential moving average; non-finite values pass through.

    `weight` in [0, 1): 0 is no smoothing. The debias divides by `1 - weight**n` so the start is
    not pulled towards zero.
    """
    if not 0.0 <= weight < 1.0:
        raise ValueError(f"EMA weight must be in [0, 1), got {weight}.")
    out = np.array(values, dtype=np.float64)
    last, count = 0.0, 0
    for i, v in enumerate(out):
        if not np.isfinite(v):
            continue
        last = last * weight + (1.0 - weight) * v
        count += 1
        out[i] = last / (1.0 - weight**count)
    return out


def minmax_indices(y: np.ndarray, max_points: int) -> np.ndarray:
    """Indices that keep, per bucket of consecutive points, the min and the max (in order).

    At most `max_points` indices (plus the last point); spikes survive, nothing is random. Series
    with `len(y) <= max_points` come back whole.
    """
    n = len(y)
    if n <= max_points:
        return np.arange(n)
    buckets = max(1, max_points // 2)
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    keep = [0, n - 1]
    finite = np.where(np.isfinite(y), y, np.nan)
    for lo, hi in zip(edges[:-1], edges[1:]):
        chunk = finite[lo:hi]
        if hi <= lo or np.isnan(chunk).all():
            continue
        keep.append(lo + int(np.nanargmin(chunk)))
        keep.append(lo + int(np.nanargmax(chunk)))
    return np.unique(np.array(keep, dtype=np.int64))


def align(series: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Put `(x, y)` series on one sorted shared x (uPlot's aligned mode), NaN where a series has
    no point. Duplicate x within a series keep their order (vertical marker lines)."""
    if not series:
        return np.zeros(0), []
    xs = np.concatenate([np.asarray(x, dtype=np.float64) for x, _ in series])
    owner = np.concatenate([np.full(len(x), i) for i, (x, _) in enumerate(series)])
    ys = np.concatenate([np.asarray(y, dtype=np.float64) for _, y in series])
    order = np.argsort(xs, kind="stable")
    out = []
    for i in range(len(series)):
        col = np.full(len(xs), np.nan)
        mask = owner[order] == i
        col[mask] = ys[order][mask]
        out.append(col)
    return xs[order], out
