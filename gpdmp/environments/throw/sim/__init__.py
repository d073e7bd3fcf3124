"""Throw-into-a-basket simulation in MuJoCo: scene, reward and success, perturbations,
evaluator."""
