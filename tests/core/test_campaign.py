"""The campaign planner's core (gpdmp.campaign) on synthetic models: candidates, coverage, the
loop's rule per plan and the active rule's choices."""

from __future__ import annotations

import numpy as np
import pytest

from gpdmp.campaign import (
    CampaignState,
    Evaluation,
    LearnedTask,
    active_scores,
    candidates,
    coverage,
    covers,
    curtail_at,
    decided,
    fewest_to_decide,
    finished,
    grid_tasks,
    model_variance,
    next_steps,
    predictive_variance,
    valid_fraction,
)
from gpdmp.model import PolynomialModel, design_matrix

RANGE = {"length": (0.30, 0.45)}


def lengths(tasks):
    return [t["length"] for t in tasks]


def evaluation(version, tasks, rates, trials=20):
    return Evaluation(version, list(tasks), [round(r * trials) for r in rates],
                      [trials] * len(tasks))


def test_candidates_grid_and_vector_product():
    c = candidates(RANGE, 16)
    assert lengths(c) == [round(0.30 + 0.01 * i, 6) for i in range(16)]
    v = candidates({"y": (0.0, 1.0), "x": (-1.0, 1.0)}, 3)
    assert len(v) == 9 and v[0] == {"x": -1.0, "y": 0.0} and v[1] == {"x": -1.0, "y": 0.5}
    with pytest.raises(ValueError, match="n_per_axis"):
        candidates(RANGE, 1)
    with pytest.raises(ValueError, match="lo < hi"):
        candidates({"length": (0.4, 0.3)}, 4)


def test_coverage_edge_cases_one_parameter():
    tasks = [{"length": x} for x in (0.30, 0.31, 0.32, 0.33, 0.34)]
    assert coverage(tasks, [0] * 5, [10] * 5) is None                      # none valid
    assert coverage(tasks, [10] * 5, [10] * 5) == {"length": [0.30, 0.34]}  # all valid
    # holes: the widest run wins; 9/10 is valid (>= 0.9), 8/10 is not
    assert coverage(tasks, [9, 0, 10, 9, 10], [10] * 5) == {"length": [0.32, 0.34]}
    assert coverage(tasks, [10, 10, 0, 10, 8], [10] * 5) == {"length": [0.30, 0.31]}
    # unordered input is sorted by the task; a lone valid task is a point
    shuffled = [tasks[3], tasks[0], tasks[4], tasks[1], tasks[2]]
    assert coverage(shuffled, [0, 0, 0, 0, 10], [10] * 5) == {"length": [0.32, 0.32]}
    assert coverage(tasks, [18] * 5, [20] * 5, threshold=0.95) is None
    assert valid_fraction([9, 0, 10, 9, 10], [10] * 5) == 0.8


def test_coverage_counts_a_task_not_run_as_not_valid():
    """trials 0: the prediction there is outside the robot's limits, not run, not valid; it
    breaks a run as a failing task does."""
    tasks = [{"length": x} for x in (0.30, 0.31, 0.32, 0.33, 0.34)]
    assert coverage(tasks, [10, 10, 0, 10, 10], [10, 10, 0, 10, 10]) == {"length": [0.30, 0.31]}
    assert coverage(tasks, [0] * 5, [0] * 5) is None
    assert coverage(tasks[:1], [0], [0], threshold=0.0) is None  # not even at threshold 0
    assert valid_fraction([10, 0, 10, 0, 10], [10, 0, 10, 10, 10]) == 0.6
    ev = Evaluation(1, tasks, [10, 10, 0, 10, 10], [10, 10, 0, 10, 10])
    assert ev.coverage() == {"length": [0.30, 0.31]}
    for succ, trials in (([1], [0]), ([-1], [10]), ([11], [10]), ([0], [-1])):
        with pytest.raises(ValueError, match="successes <= trials"):
            coverage(tasks[:1], succ, trials)


def test_curtailed_validation_gives_the_full_decision_at_every_threshold():
    """Every outcome sequence of n = 10 draws: the prefix curtail_at keeps decides valid / not
    valid exactly as the 10 draws do at 0.9 and at 0.7, with at most 10 trials."""
    import itertools

    thresholds = (0.9, 0.7)
    saved = 0
    for outcomes in itertools.product((False, True), repeat=10):
        m = curtail_at(outcomes, thresholds)
        assert 1 <= m <= 10 and decided(sum(outcomes[:m]), m, 10, thresholds)
        s = sum(outcomes[:m])
        for t in thresholds:
            full = coverage([{"length": 0.3}], [sum(outcomes)], [10], t) is not None
            assert (coverage([{"length": 0.3}], [s], [m], t) is not None) == full
        saved += 10 - m
    assert saved > 0
    # n = 20 at (0.9, 0.7): valid at both after 18 successes in a row, not valid at both after
    # 7 failures, valid at 0.7 only once 14 successes and 3 failures are in
    assert curtail_at([True] * 20, thresholds) == 18
    assert curtail_at([False] * 20, thresholds) == 7
    assert curtail_at([False] * 3 + [True] * 17, thresholds) == 17
    assert curtail_at([True] * 19 + [False], (0.9,)) == 18
    assert not decided(17, 19, 20, thresholds) and decided(18, 18, 20, thresholds)


@pytest.mark.parametrize("thresholds", [(0.9,), (0.9, 0.7), (0.5,)])
def test_batches_of_the_fewest_draws_to_decide_run_exactly_the_curtailed_trials(thresholds):
    # A robot runs validation draws in batches of fewest_to_decide: it never runs a draw the
    # curtailed count leaves out, and stops where curtail_at does (every sequence of 10).
    import itertools

    calls = draws = 0
    for outcomes in itertools.product((False, True), repeat=10):
        ran: list[bool] = []
        while batch := fewest_to_decide(sum(ran), len(ran), 10, thresholds):
            ran += outcomes[len(ran):len(ran) + batch]
            calls += 1
        assert len(ran) == curtail_at(outcomes, thresholds)
        draws += len(ran)
    assert calls < draws  # some batches hold several draws


def test_coverage_vector_tasks_is_the_largest_all_valid_box():
    tasks = [{"a": a, "b": b} for a in (0.0, 1.0, 2.0, 3.0) for b in (0.0, 1.0, 2.0)]
    ok = np.zeros((4, 3), dtype=int)
    ok[1:3, 0:3] = 1      # a 2 x 3 block: a in [1, 2], b in [0, 2]
    ok[0, 0] = 1          # an isolated cell
    ok[3, 2] = 1          # touches the block at a corner only
    succ = [10 * int(ok[i, j]) for i in range(4) for j in range(3)]
    assert coverage(tasks, succ, [10] * 12) == {"a": [1.0, 2.0], "b": [0.0, 2.0]}
    assert coverage(tasks, [0] * 12, [10] * 12) is None
    assert coverage(tasks, [10] * 12, [10] * 12) == {"a": [0.0, 3.0], "b": [0.0, 2.0]}
    with pytest.raises(ValueError, match="full grid"):
        coverage(tasks[:-1], succ[:-1], [10] * 11)


def test_covers():
    assert covers({"length": [0.30, 0.45]}, RANGE)
    assert covers({"length": [0.29, 0.46]}, RANGE)
    assert not covers({"length": [0.31, 0.45]}, RANGE)
    assert not covers(None, RANGE)
    assert not covers({"x": [0.0, 1.0]}, RANGE)


def test_predictive_variance_is_the_least_squares_formula_and_grows_outside():
    x = np.array([[-0.5], [0.0], [0.5]])
    phi = design_matrix(x, 1)
    q = design_matrix(np.linspace(-1, 1, 9)[:, None], 1)
    v = predictive_variance(phi, q, sigma2=2.0, ridge=1e-12)
    exact = 2.0 * np.einsum("mj,jk,mk->m", q, np.linalg.inv(phi.T @ phi), q)
    np.testing.assert_allclose(v, exact, rtol=1e-8)
    assert v[0] == pytest.approx(v[-1]) and v[0] > v[4]
    # fewer tasks than basis functions: finite, largest far from the one task
    q2 = design_matrix(np.linspace(-1, 1, 9)[:, None], 2)
    v1 = predictive_variance(design_matrix(np.array([[-1.0]]), 2), q2, ridge=1e-3)
    assert np.all(np.isfinite(v1)) and np.argmax(v1) == len(q) - 1


def test_model_variance_per_dimension():
    tasks = [{"length": x} for x in (0.33, 0.34, 0.37, 0.40)]
    rng = np.random.default_rng(0)
    w = rng.normal(size=(4, 2, 5))
    model = PolynomialModel([2, 0]).fit([[t["length"]] for t in tasks], w)
    var = model_variance(model, tasks, w, candidates(RANGE, 16))
    assert var.shape == (16, 2)
    assert np.ptp(var[:, 1]) < 1e-9 * var[0, 1]          # order 0: the same everywhere
    assert np.argmax(var[:, 0]) == 15                     # order 2: largest at the far end


def test_loop_validates_a_newer_version_once_then_learns():
    state = CampaignState(RANGE, tasks=[{"length": 0.37}, {"length": 0.34}],
                          learned=[LearnedTask({"length": 0.37}, 40)], model_version=1,
                          spent=40, budget=1000)
    steps = next_steps("fixed", state, 1)
    assert [s.kind for s in steps] == ["validate"] and steps[0].task is None
    state.validating = 1
    assert next_steps("fixed", state, 1) == []              # its result decides what is next
    state.validating, state.evaluation = None, evaluation(1, candidates(RANGE, 4), [0.5] * 4)
    steps = next_steps("fixed", state, 2)
    assert [(s.kind, s.task) for s in steps] == [("learn", {"length": 0.34})]
    state.model_version = 2                                  # the last validation is older
    assert [s.kind for s in next_steps("fixed", state, 2)] == ["validate"]


def test_finished_done_and_exhausted():
    c = candidates(RANGE, 4)
    state = CampaignState(RANGE, model_version=2, evaluation=evaluation(2, c, [1.0] * 4))
    assert finished(state) == "done" and next_steps("active", state, 3) == []
    state.model_version = 3      # learning went on meanwhile: the validated version 2 covers
    assert finished(state) == "done"
    state.evaluation = evaluation(2, c, [1.0, 1.0, 0.5, 1.0])  # a hole: not covered
    assert finished(state) is None
    state.evaluation, state.budget, state.spent = evaluation(3, c, [0.5] * 4), 100, 100
    assert finished(state) == "exhausted" and next_steps("grid", state, 1) == []


def test_fixed_plan_in_order_each_once():
    tasks = [{"length": x} for x in (0.37, 0.34, 0.33, 0.40)]
    state = CampaignState(RANGE, tasks=tasks, learned=[LearnedTask(tasks[0], 30)],
                          pending=[tasks[1]], model_version=1,
                          evaluation=evaluation(1, candidates(RANGE, 4), [0.5] * 4))
    steps = next_steps("fixed", state, 2)
    # 0.33 is within min_distance (1.5 cm) of the pending 0.34: skipped for now
    assert lengths([s.task for s in steps]) == [0.40]
    state.pending = []
    state.learned += [LearnedTask(t, 30) for t in tasks[1:]]
    assert next_steps("fixed", state, 2) == []                 # nothing left


def test_grid_plan_spreads_its_evenly_spaced_tasks():
    g = grid_tasks(RANGE, budget=400, cost=50, validation_cost=50)
    assert lengths(g) == [0.30, 0.35, 0.40, 0.45]
    state = CampaignState(RANGE, tasks=g)
    steps = next_steps("grid", state, 2)
    assert lengths([s.task for s in steps]) == [0.30, 0.45]
    state.learned = [LearnedTask({"length": 0.30}, 30), LearnedTask({"length": 0.45}, 30)]
    state.model_version, state.evaluation = 2, evaluation(2, candidates(RANGE, 4), [0.5] * 4)
    assert lengths([s.task for s in next_steps("grid", state, 1)]) == [0.35]
    assert len(grid_tasks(RANGE, budget=None)) == 16


def test_random_plan_is_uniform_in_range_and_reproducible():
    state = CampaignState(RANGE)
    a = next_steps("random", state, 3, np.random.default_rng(5))
    b = next_steps("random", state, 3, np.random.default_rng(5))
    assert a == b and len(a) == 3
    xs = lengths([s.task for s in a])
    assert all(0.30 <= x <= 0.45 for x in xs)
    assert min(abs(p - q) for i, p in enumerate(xs) for q in xs[i + 1:]) >= 0.015 - 1e-9
    many = lengths([next_steps("random", state, 1, np.random.default_rng(s))[0].task
                    for s in range(200)])
    assert 0.35 < np.mean(many) < 0.40 and min(many) < 0.32 and max(many) > 0.43


def synthetic_variance(peak: float) -> np.ndarray:
    """Variance [16, 2] rising towards ``peak`` (m) on both DMP dimensions."""
    x = np.array(lengths(candidates(RANGE, 16)))
    v = 1.0 + 10 * np.exp(-((x - peak) / 0.03) ** 2)
    return np.stack([v, 0.5 * v], axis=1)


@pytest.mark.parametrize("peak", [0.30, 0.45])
def test_active_picks_the_high_variance_end(peak):
    # nothing validated yet: every candidate untested (0.37 as an anchor, before any version)
    state = CampaignState(RANGE, learned=[LearnedTask({"length": 0.37}, 40)],
                          variance=synthetic_variance(peak))
    (step,) = next_steps("active", state, 1)
    assert step.kind == "learn" and step.task is not None
    assert step.task["length"] == pytest.approx(peak)
    assert step.score > 0 and "variance 1.00" in step.reason
    # with re-learning open (0.37 validated and failing everywhere), still the high-variance end
    state.learned, state.model_version = [LearnedTask({"length": 0.37}, 40, 1)], 1
    state.evaluation = evaluation(1, candidates(RANGE, 16), [0.5] * 16)
    (step,) = next_steps("active", state, 1)
    assert step.task is not None and step.task["length"] == pytest.approx(peak)


def test_active_does_not_relearn_or_pick_covered_tasks():
    c = candidates(RANGE, 16)
    # valid on 0.30-0.40, failing above; the variance is highest inside the covered part
    rates = [1.0 if t["length"] <= 0.40 + 1e-9 else 0.5 for t in c]
    state = CampaignState(RANGE, learned=[LearnedTask({"length": 0.37}, 40),
                                          LearnedTask({"length": 0.41}, 40)],
                          model_version=2, evaluation=evaluation(2, c, rates),
                          variance=synthetic_variance(0.35))
    cands, parts = active_scores(state)
    covered = [k for k, t in enumerate(cands) if t["length"] <= 0.40 + 1e-9]
    assert np.all(parts["score"][covered] == 0)
    k41 = lengths(cands).index(0.41)
    assert parts["score"][k41] == 0                               # learned, not re-learned
    (step,) = next_steps("active", state, 1)
    assert step.task is not None and step.task["length"] == pytest.approx(0.42)  # next to B


def relearn_state(tested_version: int, rate_at_41: float) -> CampaignState:
    """Valid everywhere but 0.41 m (held-out rate ``rate_at_41``), learned 0.37 (version 1) and
    0.41 (version 2), the evaluation of ``tested_version``; the variance peaks at 0.30."""
    c = candidates(RANGE, 16)
    rates = [rate_at_41 if abs(t["length"] - 0.41) < 1e-9 else 1.0 for t in c]
    return CampaignState(RANGE, learned=[LearnedTask({"length": 0.37}, 40, 1),
                                         LearnedTask({"length": 0.41}, 60, 2)],
                         model_version=2,
                         evaluation=evaluation(tested_version, c, rates),
                         variance=synthetic_variance(0.30))


def test_active_relearns_a_learned_task_that_failed_validation():
    state = relearn_state(tested_version=2, rate_at_41=0.5)
    (step,) = next_steps("active", state, 1)
    assert step.task is not None and step.task["length"] == pytest.approx(0.41)
    assert "re-learns a task that failed validation (learned 1x)" in step.reason
    cands, parts = active_scores(state)
    k = lengths(cands).index(0.41)
    assert parts["relearn"][k] == 1 and parts["F"][k] == pytest.approx(0.5)
    assert parts["C"][k] == pytest.approx(2 * 50.0)  # r_bar = 50, learned once: (1 + 1)
    # learned a second time and failing again: cost (1 + 2) r_bar, still the only choice
    again = relearn_state(tested_version=3, rate_at_41=0.5)
    again.learned.append(LearnedTask({"length": 0.41}, 50, 3))
    again.model_version = 3
    _, parts3 = active_scores(again)
    assert parts3["relearn"][k] == 2 and parts3["score"][k] < parts["score"][k]


def test_active_does_not_relearn_before_validation_or_a_valid_task():
    # 0.41 learned in version 2, the latest evaluation is of version 1: not judged yet
    cands, parts = active_scores(relearn_state(tested_version=1, rate_at_41=0.5))
    assert parts["score"][lengths(cands).index(0.41)] == 0
    steps = next_steps("active", relearn_state(tested_version=1, rate_at_41=0.5), 1)
    assert [s.kind for s in steps] == ["validate"]              # version 2 is judged first
    # validated valid: nothing to gain (F = 0), the range is covered
    covered = relearn_state(tested_version=2, rate_at_41=1.0)
    assert next_steps("active", covered, 1) == []
    # a task whose learning gave no primitive (version None) is never re-learned
    failed = relearn_state(tested_version=2, rate_at_41=0.5)
    failed.learned[1] = LearnedTask({"length": 0.41}, 200, None)
    _, parts = active_scores(failed)
    assert parts["score"][lengths(cands).index(0.41)] == 0


def test_active_batch_picks_distinct_neighbourhoods():
    state = CampaignState(RANGE, learned=[LearnedTask({"length": 0.37}, 40)],
                          variance=synthetic_variance(0.45),
                          pending=[{"length": 0.30}], min_distance=0.2)
    steps = next_steps("active", state, 4)
    xs = lengths([s.task for s in steps]) + [0.30]
    # 0.45 (highest variance), 0.42 and 0.35; every other candidate is within 3 cm of one of
    # them, of the pending 0.30 or of the learned 0.37
    assert lengths([s.task for s in steps]) == [0.45, 0.42, 0.35]
    assert min(abs(p - q) for i, p in enumerate(xs) for q in xs[i + 1:]) >= 0.2 * 0.15 - 1e-9
    assert [s.score for s in steps] == sorted([s.score for s in steps], reverse=True)


def test_bad_plan_refused():
    with pytest.raises(ValueError, match="plan must be one of"):
        next_steps("greedy", CampaignState(RANGE), 1)


def test_rounds_learn_on_every_free_slot_then_validate_the_round_once():
    # Two workers: two tasks learned at once; when one ends the other is waited for (no
    # validation of a version about to change, no learning on out-of-date validity); the
    # round's newest version is validated once, and learning resumes on its result.
    c = candidates(RANGE, 4)
    state = CampaignState(RANGE, variance=synthetic_variance(0.45))
    first = next_steps("active", state, 2)
    assert [s.kind for s in first] == ["learn", "learn"]
    a, b = (s.task for s in first)
    assert a is not None and b is not None
    state.learned = [LearnedTask(a, 30, version=1)]
    state.pending, state.model_version = [b], 1
    assert next_steps("active", state, 1) == []
    state.learned.append(LearnedTask(b, 30, version=2))
    state.pending, state.model_version = [], 2
    steps = next_steps("active", state, 2)
    assert [s.kind for s in steps] == ["validate"] and "version 2" in steps[0].reason
    state.validating = 2
    assert next_steps("active", state, 1) == []
    state.validating, state.evaluation = None, evaluation(2, c, [0.5] * 4)
    assert [s.kind for s in next_steps("active", state, 2)] == ["learn", "learn"]
