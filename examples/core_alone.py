"""The numerical core alone (no service, no simulator): imitate a demonstration, fit the global
model to a database of primitives, read the selected orders, predict and roll out a new task.

    python examples/core_alone.py

The primitives here are synthetic stand-ins for learned ones (their y weights grow linearly
with the string length, their z weights do not depend on it, plus PoWER-like smooth noise);
shapes and equations: docs/core-api.md, docs/algorithms.md.
"""

from __future__ import annotations

import numpy as np

from gpdmp import DMP, CorrelatedNoise, fit_global_model, imitate


def demonstration() -> tuple[np.ndarray, np.ndarray]:
    """One demonstration: t [T] s, pos [T, 2] m (a reach with a swing, at rest at both ends)."""
    t = np.linspace(0.0, 2.0, 1001)
    s = t / 2.0
    reach = 10 * s**3 - 15 * s**4 + 6 * s**5
    swing = np.sin(np.pi * s) ** 2
    pos = np.stack([0.3 * reach + 0.1 * swing * np.sin(3 * np.pi * s),
                    0.1 * reach + 0.15 * swing * np.cos(2 * np.pi * s)], axis=1)
    return t, pos


def synthetic_primitives(dmp: DMP, lengths: np.ndarray, seed: int = 0) -> np.ndarray:
    """Stand-ins for learned primitives at ``lengths`` [K]: weights [K, 2, N] whose y grows
    linearly with the length and whose z does not depend on it, plus PoWER-like smooth noise
    (covariance R^-1, gpdmp.power)."""
    rng = np.random.default_rng(seed)
    noise = CorrelatedNoise(dmp.config.n_kernels)
    return np.stack([np.stack([dmp.weights[0] * (1 + 3 * (length - 0.37)), dmp.weights[1]])
                     + noise.sample(rng, 2, scale=0.1) for length in lengths])


def main() -> None:
    t, pos = demonstration()
    # Imitation (paper eqs. 1-6): DMP weights [D, N] = [2, 55].
    dmp = imitate(t, pos, dims=("y", "z"))
    rmse = np.sqrt(np.mean((dmp.rollout().pos - pos) ** 2))
    print(f"imitated: weights {dmp.weights.shape}, reproduction RMSE {1e3 * rmse:.3f} mm")

    # A database of K primitives at their task parameters (the string length l, m).
    lengths = np.array([0.33, 0.34, 0.37, 0.40, 0.42])
    W = synthetic_primitives(dmp, lengths)  # [K, 2, 55]

    # The global model w(l) = V^T phi(l) (eqs. 7-13), its order per dimension chosen by the
    # modified BIC (eq. 24) among the admissible ones (J <= K - 1). (At small K it tends to
    # pick a higher order than the truth's: README, "Findings".)
    model, selection = fit_global_model(lengths, W)
    print(f"K = {len(lengths)}: selected orders y = {selection.orders[0]}, "
          f"z = {selection.orders[1]} (truth: y linear, z constant)")

    # Predict the starting policy for an unseen task and roll it out.
    predicted = DMP(dmp.config, model.predict([0.45])[0])
    trajectory = predicted.rollout()
    print(f"predicted l = 0.45 m: {len(trajectory.t)} steps over {trajectory.t[-1]:.2f} s, "
          f"end at y = {trajectory.pos[-1, 0]:.3f} m, z = {trajectory.pos[-1, 1]:.3f} m, "
          f"peak |acc| {np.abs(trajectory.acc).max():.1f} m/s^2")


if __name__ == "__main__":
    main()
