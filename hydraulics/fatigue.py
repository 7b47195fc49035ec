"""Pressure-cycle counting for fatigue: rainflow counting (ASTM E1049-85, the three-point stack method) of a sampled
chamber pressure.

Hoses, seals and cylinder tubes fail by the number of pressure cycles of large range more than by the peak
pressure. :func:`rainflow_ranges` turns a pressure signal (Pa) into its cycles — each a range and a count of 1 (a
full cycle closed inside the signal) or 0.5 (a half cycle of the residue) — and :func:`count_cycles` sums the counts
of the cycles whose range exceeds a threshold (e.g. 5 MPa). Pure numpy; no simulator.
"""

from __future__ import annotations

import numpy as np


def turning_points(signal: np.ndarray) -> np.ndarray:
    """The signal's reversals: its first and last samples and every local extremum (plateaus kept once)."""
    x = np.asarray(signal, dtype=float).ravel()
    if x.size < 3:
        return x.copy()
    keep = np.concatenate(([True], x[1:] != x[:-1]))  # drop repeated samples (a plateau is one point)
    x = x[keep]
    if x.size < 3:
        return x
    d = np.diff(x)
    reversal = d[:-1] * d[1:] < 0
    return np.concatenate(([x[0]], x[1:-1][reversal], [x[-1]]))


def rainflow_ranges(signal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ranges, counts) of the rainflow cycles of ``signal`` (ranges in the signal's unit; counts 1.0 or 0.5).

    The three-point method of ASTM E1049-85 §5.4.4: with X the range of the latest two reversals on the stack and Y
    the range of the two before, X ≥ Y closes a cycle of range Y — a half cycle if Y holds the signal's first
    point (which is then dropped), a full cycle otherwise (its two points are removed); what stays on the stack at
    the end counts as half cycles."""
    ranges: list[float] = []
    counts: list[float] = []
    stack: list[float] = []
    for point in turning_points(signal):
        stack.append(float(point))
        while len(stack) >= 3:
            x = abs(stack[-1] - stack[-2])
            y = abs(stack[-2] - stack[-3])
            if x < y:
                break
            if len(stack) == 3:  # Y holds the starting point: a half cycle, the start is discarded
                ranges.append(y)
                counts.append(0.5)
                stack.pop(0)
            else:
                ranges.append(y)
                counts.append(1.0)
                last = stack.pop()
                stack.pop()
                stack.pop()
                stack.append(last)
    for a, b in zip(stack[:-1], stack[1:]):
        ranges.append(abs(b - a))
        counts.append(0.5)
    return np.asarray(ranges, dtype=float), np.asarray(counts, dtype=float)


def count_cycles(signal: np.ndarray, min_range: float) -> float:
    """Rainflow cycles of ``signal`` whose range exceeds ``min_range`` (full cycles 1, half cycles 0.5)."""
    ranges, counts = rainflow_ranges(signal)
    return float(counts[ranges > min_range].sum())
