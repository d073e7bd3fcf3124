"""Double-word (double-double) arithmetic on numpy arrays, for sums that must be reversible.

A double-word number is a pair of float64 arrays (hi, lo) with x = hi + lo, |lo| <= ulp(hi) / 2:
about 106 significant bits (unit roundoff u^2 ~ 1.2e-32 with u = 2^-53). `gpdmp.stats` keeps its
sums in this form so that adding a primitive and retracting it later cancel to ~u^2 of the
largest sum ever held, not to ~u of it as plain float64 sums do.

The algorithms are the classic error-free transformations (Knuth's TwoSum, Dekker's splitting
and product) and the double-word operations of Joldes, Muller & Popescu, "Tight and rigorous error
bounds for basic building blocks of double-word arithmetic" (ACM TOMS 44, 2017), whose relative
error bounds are quoted per function (u = 2^-53). numpy has no fused multiply-add, hence
Dekker's product. Valid while no intermediate overflows or underflows: |values| below ~1e150
(products) and above ~1e-150 (below that a product loses bits, an absolute error < 1e-300).

numpy-quaddtype (binary128) was tried instead: its einsum crashed the interpreter (1.0.0) and a
[55, 5] x [5, 55] product took 3.4 ms, so the few operations needed are written here, each
tested against exact rational arithmetic (tests/core/test_doubleword.py).
"""

from __future__ import annotations

import numpy as np

__all__ = ["DW", "add", "from_float", "mul", "mul_float", "neg", "sqrt", "sub", "sum_axis",
           "div", "to_float", "two_prod", "two_sum"]

DW = tuple[np.ndarray, np.ndarray]
_SPLITTER = 134217729.0  # 2^27 + 1: Dekker's splitting constant for 53-bit significands


def two_sum(a: np.ndarray, b: np.ndarray) -> DW:
    """s + e = a + b exactly, s = fl(a + b) (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _fast_two_sum(a: np.ndarray, b: np.ndarray) -> DW:
    """s + e = a + b exactly when |a| >= |b| (or a = 0) (Dekker)."""
    s = a + b
    return s, b - (s - a)


def _split(a: np.ndarray) -> DW:
    c = _SPLITTER * a
    hi = c - (c - a)
    return hi, a - hi


def two_prod(a: np.ndarray, b: np.ndarray) -> DW:
    """p + e = a * b exactly, p = fl(a * b) (Dekker; no overflow, no underflow)."""
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def from_float(a: np.ndarray) -> DW:
    a = np.asarray(a, dtype=float)
    return a.copy(), np.zeros_like(a)


def to_float(x: DW) -> np.ndarray:
    """hi + lo rounded to float64."""
    return x[0] + x[1]


def neg(x: DW) -> DW:
    return -x[0], -x[1]


def add(x: DW, y: DW) -> DW:
    """x + y, relative error <= 3 u^2 of the result, cancellation included (AccurateDWPlusDW)."""
    sh, sl = two_sum(x[0], y[0])
    th, tl = two_sum(x[1], y[1])
    vh, vl = _fast_two_sum(sh, sl + th)
    return _fast_two_sum(vh, tl + vl)


def sub(x: DW, y: DW) -> DW:
    return add(x, neg(y))


def mul_float(x: DW, b: np.ndarray) -> DW:
    """x * b for a float64 b, relative error <= 1.5 u^2 (DWTimesFP1)."""
    ch, cl1 = two_prod(x[0], b)
    th, tl1 = _fast_two_sum(ch, x[1] * b)
    return _fast_two_sum(th, tl1 + cl1)


def mul(x: DW, y: DW) -> DW:
    """x * y, relative error <= 7 u^2 (DWTimesDW1)."""
    ch, cl1 = two_prod(x[0], y[0])
    cl3 = cl1 + (x[0] * y[1] + x[1] * y[0])
    return _fast_two_sum(ch, cl3)


def div(x: DW, y: DW) -> DW:
    """x / y, relative error <= 15 u^2 (DWDivDW2)."""
    th = x[0] / y[0]
    rh, rl = mul_float(y, th)
    pih, pil = two_sum(x[0], -rh)
    delta = pih + ((pil - rl) + x[1])
    return _fast_two_sum(th, delta / y[0])


def sqrt(x: DW) -> DW:
    """Square root of x >= 0 by one Newton step from the float64 root (0 for x <= 0)."""
    s = np.sqrt(np.maximum(x[0], 0.0))
    p, e = two_prod(s, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(s > 0, (((x[0] - p) - e) + x[1]) / (2.0 * s), 0.0)
    return _fast_two_sum(s, t)


def sum_axis(x: DW, axis: int = 0) -> DW:
    """Sum along one axis by pairwise (tree) reduction: log2(n) vectorised double-word adds,
    each with relative error <= 3 u^2 of its result."""
    hi, lo = np.moveaxis(x[0], axis, 0), np.moveaxis(x[1], axis, 0)
    if hi.shape[0] == 0:
        return np.zeros(hi.shape[1:]), np.zeros(hi.shape[1:])
    while hi.shape[0] > 1:
        half = hi.shape[0] // 2
        top = 2 * half
        h, lw = add((hi[:half], lo[:half]), (hi[half:top], lo[half:top]))
        if top < hi.shape[0]:   # odd count: carry the last one over
            h, lw = np.concatenate([h, hi[top:]]), np.concatenate([lw, lo[top:]])
        hi, lo = h, lw
    return hi[0], lo[0]
