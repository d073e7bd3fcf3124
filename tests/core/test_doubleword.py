"""Double-word arithmetic against exact rational arithmetic: the documented error bounds."""

from fractions import Fraction

import numpy as np
import pytest

from gpdmp import doubleword as dw

U2 = Fraction(1, 2**106)   # u^2, u = 2^-53


def exact(x) -> list[Fraction]:
    hi, lo = np.broadcast_arrays(*x)
    return [Fraction(float(h)) + Fraction(float(low)) for h, low in zip(hi.ravel(), lo.ravel(),
                                                                       strict=True)]


def rel_errors(got, want: list[Fraction]) -> list[Fraction]:
    return [abs(g - v) / abs(v) for g, v in zip(exact(got), want, strict=True) if v != 0]


def sample(rng, n, spread=30):
    """Random floats over many binades, both signs."""
    return rng.normal(size=n) * 2.0 ** rng.integers(-spread, spread, n)


def double_words(rng, n):
    hi = sample(rng, n)
    lo = hi * rng.uniform(-1, 1, n) * 2.0**-54      # |lo| <= ulp(hi) / 2
    return dw.two_sum(hi, lo)


def test_two_sum_and_two_prod_are_exact():
    rng = np.random.default_rng(0)
    a, b = sample(rng, 2000), sample(rng, 2000)
    s = dw.two_sum(a, b)
    p = dw.two_prod(a, b)
    for x, y, got_s, got_p in zip(a, b, exact(s), exact(p), strict=True):
        assert got_s == Fraction(float(x)) + Fraction(float(y))
        assert got_p == Fraction(float(x)) * Fraction(float(y))


@pytest.mark.parametrize("op, fn, bound", [
    ("add", dw.add, 3), ("sub", dw.sub, 3), ("mul", dw.mul, 7), ("div", dw.div, 15)])
def test_operations_stay_within_their_error_bounds(op, fn, bound):
    rng = np.random.default_rng(1)
    x, y = double_words(rng, 3000), double_words(rng, 3000)
    if op in ("add", "sub"):   # heavy cancellation included: y close to -x (or x)
        near = rng.uniform(size=3000) < 0.5
        sign = -1.0 if op == "add" else 1.0
        y = (np.where(near, sign * x[0] * (1 + 2.0**-40), y[0]), np.where(near, 0.0, y[1]))
    ex, ey = exact(x), exact(y)
    want = {"add": [a + b for a, b in zip(ex, ey, strict=True)],
            "sub": [a - b for a, b in zip(ex, ey, strict=True)],
            "mul": [a * b for a, b in zip(ex, ey, strict=True)],
            "div": [a / b for a, b in zip(ex, ey, strict=True)]}[op]
    assert max(rel_errors(fn(x, y), want)) <= bound * U2


def test_mul_float_and_sqrt():
    rng = np.random.default_rng(2)
    x, b = double_words(rng, 2000), sample(rng, 2000)
    want = [v * Fraction(float(f)) for v, f in zip(exact(x), b, strict=True)]
    assert max(rel_errors(dw.mul_float(x, b), want)) <= Fraction(3, 2) * U2
    pos = (np.abs(x[0]), np.sign(x[0]) * x[1])
    root = dw.sqrt(pos)
    for r, v in zip(exact(root), exact(pos), strict=True):
        assert abs(r * r - v) / v <= 8 * U2
    assert exact(dw.sqrt(dw.from_float(np.array([0.0]))))[0] == 0


def test_sum_axis_is_pairwise_accurate_and_a_sum_cancels_its_own_terms():
    rng = np.random.default_rng(3)
    terms = dw.two_prod(sample(rng, 1001, 10), sample(rng, 1001, 10))
    total = dw.sum_axis(terms)
    want = sum(exact(terms), Fraction(0))
    bound = 3 * U2 * 10 * sum((abs(v) for v in exact(terms)), Fraction(0))
    assert abs(exact(total)[0] - want) <= bound
    # Adding 1000 products one by one and subtracting them in another order leaves ~u^2 of
    # the largest sum held (plain float64 would leave ~u of it).
    acc = (np.zeros(1), np.zeros(1))
    big = 0.0
    for i in range(1000):
        acc = dw.add(acc, (terms[0][i:i + 1], terms[1][i:i + 1]))
        big = max(big, abs(float(acc[0][0])))
    for i in rng.permutation(1000):
        acc = dw.sub(acc, (terms[0][i:i + 1], terms[1][i:i + 1]))
    assert abs(dw.to_float(acc)[0]) <= 1e-28 * big
