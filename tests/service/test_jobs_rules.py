"""The queue's table (gpdmp.service.jobs.TRANSITIONS) walked cell by cell, without a database:
every (state, event) pair is allowed with its target, answered unchanged, or refused with its
error, and the README shows the table as it is. The routes' mapping of the domain errors to
HTTP is checked here too."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from gpdmp.constants import JOB_STATUSES
from gpdmp.service import jobs
from gpdmp.service.errors import (
    Conflict,
    Invalid,
    JobNotFound,
    LeaseLost,
    NotAllowed,
    NotFound,
    QueueRefusal,
    ServiceError,
)
from gpdmp.service.http_errors import status_of

README = Path(__file__).resolve().parents[2] / "gpdmp" / "service" / "README.md"
STATES = (None, *JOB_STATUSES)
FACTS = [jobs.Facts(retryable=r, attempts_left=a)
         for r, a in itertools.product((True, False), repeat=2)]  # with the current lease
Q, R, DONE, FAILED, DEAD, C = JOB_STATUSES
# What the queue promises, written out independently of the table (None: unchanged).
EXPECTED_MOVES = {
    (None, "submit"): Q, (Q, "claim"): R, (Q, "cancel"): C, (R, "heartbeat"): R,
    (R, "complete"): DONE, (R, "release"): Q, (R, "cancel"): C,
    (DONE, "complete"): None, (C, "heartbeat"): None, (C, "fail"): None,
    (C, "release"): None, (C, "cancel"): None,
}


def test_every_state_and_event_has_a_rule():
    assert set(jobs.TRANSITIONS) == set(itertools.product(STATES, jobs.EVENTS))


@pytest.mark.parametrize("state, event", sorted(jobs.TRANSITIONS, key=str))
def test_each_cell_moves_stays_or_refuses_with_its_error(state, event):
    for facts in FACTS:
        try:
            to = jobs.decide(7, state, event, facts)
        except QueueRefusal as exc:
            assert (state, event) not in EXPECTED_MOVES
            assert (exc.job_id, exc.state, exc.event) == (7, state, event)
            assert exc.reason and exc.message == f"job 7: {exc.reason}"
            # No lease is left on a queued, failed or dead job: the worker's events there are
            # a lost lease; every other refusal is the table's NotAllowed.
            lost = event in jobs.LEASED and state in (Q, FAILED, DEAD)
            assert type(exc) is (LeaseLost if lost else NotAllowed), (state, event)
            continue
        if (state, event) == (R, "fail"):
            assert to == (FAILED if not facts.retryable else Q if facts.attempts_left else DEAD)
        elif (state, event) == (R, "expire"):
            assert to == (Q if facts.attempts_left else DEAD)
        else:
            assert to == EXPECTED_MOVES[state, event], (state, event)


@pytest.mark.parametrize("state", STATES)
def test_without_the_current_lease_a_workers_event_is_lease_lost_everywhere(state):
    for event in jobs.EVENTS:
        facts = jobs.Facts(lease_held=False)
        if event in jobs.LEASED:
            with pytest.raises(LeaseLost):
                jobs.decide(7, state, event, facts)
        else:  # the user's and the service's events need no lease
            assert _answer(state, event, facts) == _answer(
                state, event, jobs.Facts())


def _answer(state, event, facts):
    try:
        return jobs.decide(7, state, event, facts)
    except QueueRefusal as exc:
        return type(exc)


def test_nothing_leaves_an_ended_state():
    for (state, event), rule in jobs.TRANSITIONS.items():
        if state in jobs.ENDED:
            assert not isinstance(rule, tuple), (state, event)  # Stay or Refuse only
    targets = {go.to for rule in jobs.TRANSITIONS.values() if isinstance(rule, tuple)
               for go in rule}
    assert targets == set(JOB_STATUSES)  # and every state is reachable


def test_the_last_move_of_a_cell_has_no_guard():
    # The first move whose guard holds applies: the last one must always hold.
    for rule in jobs.TRANSITIONS.values():
        if isinstance(rule, tuple):
            assert rule[-1].when is None


def render() -> str:
    """The table as the README shows it."""
    def cell(rule: jobs.Rule) -> str:
        if isinstance(rule, jobs.Refuse):
            return rule.error.__name__
        if isinstance(rule, jobs.Stay):
            return "unchanged"
        return ", ".join(f"**{go.to}**" + (f" ({go.when.name})" if go.when else "")
                         for go in rule)

    lines = ["| state \\ event | " + " | ".join(jobs.EVENTS) + " |",
             "|---" * (len(jobs.EVENTS) + 1) + "|"]
    for state in STATES:
        cells = [cell(jobs.TRANSITIONS[state, event]) for event in jobs.EVENTS]
        lines.append(f"| {state or '(new)'} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def test_the_readme_shows_the_table_as_it_is():
    assert render() in README.read_text(), "service/README.md: paste render() of this test"


@pytest.mark.parametrize("error, status", [
    (NotFound("skill 'x'"), 404), (JobNotFound(3), 404), (Conflict("exists"), 409),
    (NotAllowed(3, "the job has ended (done)", state="done", event="heartbeat"), 409),
    (LeaseLost(3, "not the current lease"), 409), (Invalid(("body", "task"), "bad"), 422),
])
def test_domain_errors_map_to_one_status_each(error: ServiceError, status: int):
    assert status_of(error) == status
