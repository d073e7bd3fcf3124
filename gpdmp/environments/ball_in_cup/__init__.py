"""The ball-in-a-cup environment plugin: the MuJoCo scene, its perturbations and streams, the
demonstration and the paper's experiments on it."""
