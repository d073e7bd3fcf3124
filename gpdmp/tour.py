"""A tour of the numerical core on synthetic data: imitate, fit a global model, select orders.

Run with ``python -m gpdmp.tour``. It prints the reproduction error of both imitation methods and
the model-selection table for a database of synthetic primitives whose y weights depend
quadratically on the string length and whose z weights do not depend on it.
"""

from __future__ import annotations

import argparse

import numpy as np

from gpdmp.dmp import imitate
from gpdmp.power import CorrelatedNoise
from gpdmp.selection import CRITERIA, fit_global_model


def synthetic_demonstration(duration: float = 2.0, rate: float = 500.0
                            ) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 2-D reaching-and-swinging motion that starts and ends at rest: t [T], pos [T, 2]."""
    t = np.arange(int(duration * rate) + 1) / rate
    s = t / duration
    reach = 10 * s**3 - 15 * s**4 + 6 * s**5
    window = np.sin(np.pi * s) ** 2
    pos = np.stack([0.3 * reach + 0.1 * window * np.sin(3 * np.pi * s),
                    0.1 * reach + 0.15 * window * np.cos(2 * np.pi * s)], axis=1)
    return t, pos


def main(argv: list[str] | None = None) -> None:
    """``gpdmp-tour`` (``python -m gpdmp.tour``): no options beyond ``--help`` and
    ``--version``."""
    from gpdmp.version import add_version

    parser = argparse.ArgumentParser(
        prog="gpdmp-tour", description="A tour of gpdmp's numerical core on synthetic data (no "
        "simulator, no service): imitate a demonstration with both imitation methods, fit a "
        "global model to synthetic primitives (y quadratic in the string length, z constant) "
        "and print every criterion's order choice and the modified BIC per order.")
    add_version(parser)
    parser.parse_args(argv)
    t, pos = synthetic_demonstration()
    print(f"demonstration: {len(t)} samples over {t[-1]:.1f} s, dims (y, z)")
    for method in ("ridge", "locally_weighted"):
        dmp = imitate(t, pos, dims=("y", "z"), method=method)
        err = np.sqrt(np.mean((dmp.rollout().pos - pos) ** 2))
        print(f"  imitation {method:>16}: reproduction RMSE {1e3 * err:.3f} mm")

    base = imitate(t, pos, dims=("y", "z")).weights
    rng = np.random.default_rng(0)
    lengths = np.array([0.30, 0.33, 0.34, 0.37, 0.40, 0.42, 0.45])
    x = (lengths - 0.37) / 0.05
    # Learned primitives differ by what PoWER's exploration left in them: smooth noise with
    # covariance R^-1 (gpdmp.power), here of std ~10 in the middle of the motion.
    noise_model = CorrelatedNoise(base.shape[1])
    weights = []
    for xi in x:
        noise = noise_model.sample(rng, 2, scale=0.1)
        y = base[0] * (1 + 0.3 * xi + 0.2 * xi**2)      # quadratic in the string length
        z = base[1]                                      # independent of it
        weights.append(np.stack([y, z]) + noise)
    model, sel = fit_global_model(lengths, np.array(weights))
    print(f"\nglobal model over K = {len(lengths)} synthetic primitives "
          f"(truth: y quadratic, z constant)")
    print(f"  selected orders (modified BIC): y = {sel.orders[0]}, z = {sel.orders[1]}")
    for d, name in enumerate(("y", "z")):
        print(f"  {name}: " + "  ".join(f"{c}->{sel.chosen(c)[d]}" for c in CRITERIA))
        col = sel.table["modified_bic"][d]
        print("     modified BIC per order: "
              + ", ".join(f"{p}: {v:.1f}" for p, v in col.items()))
    pred = model.predict([0.43])[0]
    print(f"  predicted weights at l = 0.43 m: y[:3] = {np.round(pred[0, :3], 1)}")


if __name__ == "__main__":
    main()
