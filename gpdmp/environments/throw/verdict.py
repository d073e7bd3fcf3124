"""The rule that decides the verdict of ``gpdmp-worker experiment throw``, fixed (and
committed) before the experiment was first run.

Per seed, every method (the global model, LWR, nearest) predicts a primitive at each cell of the
held-out grid of the task plane from the same learned primitives, and each prediction's
held-out success rate is measured (>= 20 draws per cell on held-out streams). A method's score on
a seed is its success rate averaged over the grid's cells. Against each baseline:

- ``"better"``: the model's score exceeds the baseline's by at least ``MARGIN`` on every seed;
- ``"worse"``: the baseline's exceeds the model's by at least ``MARGIN`` on every seed;
- ``"no clear difference"`` otherwise.

Cells with a success rate of at least ``VALID_RATE`` count as valid; their number is reported
beside the verdict but does not decide it.
"""

from __future__ import annotations

from collections.abc import Sequence

from gpdmp.campaign import VALID_RATE

__all__ = ["MARGIN", "VALID_RATE", "verdict"]

MARGIN = 0.1


def verdict(model: Sequence[float], baseline: Sequence[float], margin: float = MARGIN) -> str:
    """The verdict word from the per-seed scores (mean held-out success rate over the grid) of
    the model and of one baseline, seed by seed."""
    if len(model) != len(baseline) or not model:
        raise ValueError("one score per seed for both, at least one seed")
    # Rounded: 0.5 - 0.6 is -0.0999... in floating point, and a difference of exactly the
    # margin counts.
    differences = [round(m - b, 9) for m, b in zip(model, baseline, strict=True)]
    if all(d >= margin for d in differences):
        return "better"
    if all(d <= -margin for d in differences):
        return "worse"
    return "no clear difference"
