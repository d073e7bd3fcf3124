"""Calibration levels: named, frozen, the default is the chosen one, today's S1 kept."""

from pathlib import Path

import pytest

from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.environments.ball_in_cup.sim import perturb
from gpdmp.environments.ball_in_cup.sim.levels import DEFAULT_LEVEL, LEVELS, get_level


def test_s1_is_the_precalibration_task():
    s1 = get_level("S1")
    assert (s1.half_width, s1.depth) == (0.045, 0.08)
    assert s1.perturbation == perturb.S1


def test_default_task_uses_the_default_level():
    env = BallInCupEnvironment(nthread=1)
    try:
        lv = get_level(DEFAULT_LEVEL)
        assert env.level == lv
        assert env.evaluator.spec.half_width == lv.half_width
        assert env.evaluator.spec.depth == lv.depth
        assert env.evaluator.perturbation == lv.perturbation
    finally:
        env.close()


def test_explicit_spec_and_perturbation_override_the_level():
    env = BallInCupEnvironment(nthread=1, level="C1", perturbation=perturb.NONE)
    try:
        assert env.evaluator.perturbation == perturb.NONE
        assert env.evaluator.spec.half_width == LEVELS["C1"].half_width
    finally:
        env.close()


def test_default_is_the_calibrations_choice_among_the_protocols_levels():
    import json

    from gpdmp.environments.ball_in_cup.experiments import protocol

    cal = json.loads((Path(__file__).parents[2] / "benchmarks/results/paper/calibration.json")
                     .read_text())
    assert DEFAULT_LEVEL in protocol.load()["calibration"]["levels"]
    assert cal["chosen"] == DEFAULT_LEVEL and cal["premise_met"]
    assert cal["protocol"]["sha256"] == protocol.record()["sha256"]
    # A faithful ball-in-a-cup toy: inner width <= 10 cm for the 4 cm ball.
    assert 2 * get_level(DEFAULT_LEVEL).half_width <= 0.10


def test_unknown_level_is_refused():
    with pytest.raises(ValueError, match="unknown level"):
        get_level("nope")
    assert len(LEVELS) == len({lv.name for lv in LEVELS.values()})
