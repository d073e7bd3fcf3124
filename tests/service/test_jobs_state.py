"""The queue's state machine under random interleavings (hypothesis), and concurrent claimers.

The stateful test drives service.jobs directly (the functions the routes call, each in its own
write session, as the routes do) on a real database with a clock of its own: several workers
claim, heartbeat, complete, fail and hand back; users submit and cancel; time jumps past
leases. After every step: no job is done twice or lost, no job is held by two live leases,
and every call by the current lease holder is accepted while every other is refused.
"""

from __future__ import annotations

import datetime as dt
import threading

import httpx
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule
from sqlalchemy import func, select

from gpdmp.service import jobs
from gpdmp.service.caches import Caches
from gpdmp.service.db import make_engine, read_session, write_session
from gpdmp.service.errors import QueueRefusal
from gpdmp.service.migrate import upgrade
from gpdmp.service.schemas import JobComplete, JobCreate, JobFail, JobHeartbeat
from gpdmp.service.skills import ensure_default_skills
from gpdmp.service.tables import Job, Primitive, Skill

LEASE = 10.0  # s
WORKERS = ("w0", "w1", "w2")
# The examples share one database, so their clock only moves forward: each starts a day after
# the last one ended, and the leases of earlier examples' jobs have expired by then.
CLOCK = [dt.datetime(2026, 1, 1, tzinfo=dt.UTC)]


def _refused(call) -> bool:
    """Run ``call``; True if the queue refused it (NotAllowed or LeaseLost: a 409)."""
    try:
        call()
    except QueueRefusal:
        return True
    return False


def queue_machine(engine, weights: dict[str, list[float]]):
    caches = Caches()  # the database's, as its app would own them

    class Queue(RuleBasedStateMachine):
        def __init__(self) -> None:
            super().__init__()
            CLOCK[0] += dt.timedelta(days=1)
            self.ids: list[int] = []  # the jobs this example submitted
            self.held: dict[str, tuple[int, str]] = {}  # worker -> (job id, its lease token)

        @property
        def now(self) -> dt.datetime:
            return CLOCK[0]

        def _row(self, job_id: int) -> Job:
            with read_session(engine) as session:
                return session.get_one(Job, job_id)

        def _current(self, worker: str) -> bool:
            """Is the lease this worker holds the job's current, unexpired one?"""
            job_id, token = self.held[worker]
            row = self._row(job_id)
            if row.status != jobs.RUNNING or row.lease_token_hash != jobs.token_hash(token):
                return False
            assert row.lease_expires_at is not None  # a running job has a lease
            return self.now <= row.lease_expires_at

        @rule()
        def submit(self) -> None:
            body = JobCreate(task={"length": 0.40}, init="demonstration")
            with write_session(engine) as session:
                answer = jobs.submit(session, caches.specs, body, None, max_attempts=3,
                                     now=self.now)
            self.ids.append(answer.content["id"])

        @rule(worker=st.sampled_from(WORKERS))
        def claim(self, worker: str) -> None:
            with read_session(engine) as session:
                queued = session.scalar(select(func.count()).where(
                    Job.status == jobs.QUEUED)) or 0
                expired = session.scalar(select(func.count()).where(
                    Job.status == jobs.RUNNING, Job.lease_expires_at < self.now)) or 0
            with write_session(engine) as session:
                claimed = jobs.claim(session, worker, None, lease_seconds=LEASE, now=self.now)
            # Something is claimable exactly when a job is queued or a lease has expired.
            assert (claimed is not None) == (queued + expired > 0)
            if claimed is not None:
                assert claimed.job.status == jobs.RUNNING
                self.held[worker] = (claimed.job.id, claimed.token)

        @precondition(lambda self: self.held)
        @rule(data=st.data())
        def heartbeat(self, data) -> None:
            worker = data.draw(st.sampled_from(sorted(self.held)))
            job_id, token = self.held[worker]
            expected = self._current(worker) or (
                self._row(job_id).status == jobs.CANCELLED
                and self._row(job_id).lease_token_hash == jobs.token_hash(token))
            with write_session(engine) as session:
                refused = _refused(lambda: jobs.heartbeat(
                    session, job_id, JobHeartbeat(lease_token=token), lease_seconds=LEASE,
                    now=self.now))
            assert refused != expected

        @precondition(lambda self: self.held)
        @rule(data=st.data())
        def complete(self, data) -> None:
            worker = data.draw(st.sampled_from(sorted(self.held)))
            job_id, token = self.held[worker]
            row = self._row(job_id)
            repeat = row.status == jobs.DONE and row.lease_token_hash == jobs.token_hash(token)
            expected = self._current(worker) or repeat
            body = JobComplete(lease_token=token, weights=weights, reward=0.9,
                               progress={"rollouts": 20})
            with write_session(engine) as session:
                refused = _refused(lambda: jobs.complete(session, caches.specs, caches.stacks,
                                                         job_id, body, now=self.now))
            assert refused != expected

        @precondition(lambda self: self.held)
        @rule(data=st.data(), retryable=st.booleans(), release=st.booleans())
        def fail(self, data, retryable: bool, release: bool) -> None:
            worker = data.draw(st.sampled_from(sorted(self.held)))
            job_id, token = self.held[worker]
            row = self._row(job_id)
            expected = self._current(worker) or (
                row.status == jobs.CANCELLED and row.lease_token_hash == jobs.token_hash(token))
            attempts = row.attempts
            body = JobFail(lease_token=token, error="boom", retryable=retryable, release=release)
            with write_session(engine) as session:
                refused = _refused(lambda: jobs.fail(session, job_id, body, now=self.now))
            assert refused != expected
            after = self._row(job_id)
            if expected and row.status == jobs.RUNNING:
                if release:
                    assert (after.status, after.attempts) == (jobs.QUEUED, attempts - 1)
                elif not retryable:
                    assert after.status == jobs.FAILED
                else:
                    assert after.status == (jobs.DEAD if attempts >= 3 else jobs.QUEUED)

        @precondition(lambda self: self.ids)
        @rule(data=st.data())
        def cancel(self, data) -> None:
            job_id = data.draw(st.sampled_from(self.ids))
            before = self._row(job_id).status
            with write_session(engine) as session:
                refused = _refused(lambda: jobs.cancel(session, job_id, now=self.now))
            assert refused == (before in jobs.ENDED - {jobs.CANCELLED})
            assert self._row(job_id).status == (before if refused else jobs.CANCELLED)

        @rule(seconds=st.sampled_from([1.0, LEASE / 2, LEASE + 1.0]))
        def advance(self, seconds: float) -> None:
            CLOCK[0] += dt.timedelta(seconds=seconds)

        @invariant()
        def nothing_lost_or_done_twice(self) -> None:
            with read_session(engine) as session:
                rows = {j.id: j for j in session.scalars(select(Job).where(
                    Job.id.in_(self.ids)))}
                per_job = dict(session.execute(
                    select(Primitive.job_id, func.count()).where(Primitive.job_id.is_not(None))
                    .group_by(Primitive.job_id)).all())
                version = session.scalar(select(Skill.current_version).where(
                    Skill.name == "ball-in-cup"))
                stored = session.scalar(select(func.count()).select_from(Primitive))
            assert sorted(rows) == sorted(self.ids)  # no job lost
            for job_id, row in rows.items():
                assert per_job.get(job_id, 0) == (row.status == jobs.DONE), row.status
                assert 0 <= row.attempts <= row.max_attempts
                if row.status == jobs.DEAD:
                    assert row.attempts == row.max_attempts
                if row.status == jobs.QUEUED:
                    assert row.lease_token_hash is None
            assert version == stored  # one model version per stored primitive

        @invariant()
        def at_most_one_live_lease(self) -> None:
            live: dict[int, int] = {}
            for worker in self.held:
                if self._current(worker):
                    job_id = self.held[worker][0]
                    live[job_id] = live.get(job_id, 0) + 1
            assert all(n == 1 for n in live.values()), live

    return Queue


@pytest.mark.slow  # hypothesis: 40 random interleavings of the queue (8-18 s here)
@pytest.mark.parametrize("examples", [40])
def test_queue_state_machine(migrated_url, weights_for, examples):
    engine = make_engine(migrated_url)
    ensure_default_skills(lambda: write_session(engine))
    try:
        machine = queue_machine(engine, weights_for(0.40))
        machine.TestCase.settings = settings(
            max_examples=examples if migrated_url.startswith("sqlite") else examples // 2,
            stateful_step_count=30, deadline=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
        machine.TestCase().runTest()
    finally:
        engine.dispose()


def test_concurrent_claimers_on_two_servers_claim_each_job_once(database_url, start_server):
    """8 claimers on two server processes race for 60 jobs: each is handed out exactly once."""
    if not database_url.startswith("sqlite"):
        upgrade(database_url)
    servers = [start_server({"GPDMP_DATABASE_URL": database_url}) for _ in range(2)]
    with httpx.Client(base_url=servers[0].url, timeout=30) as http:
        ids = [http.post("/jobs", json={"task": {"length": 0.4}, "init": "demonstration"}
                         ).json()["id"] for _ in range(60)]
    claimed: list[tuple[str, int]] = []
    errors: list[str] = []
    barrier = threading.Barrier(8)

    def claimer(index: int) -> None:
        with httpx.Client(base_url=servers[index % 2].url, timeout=60) as http:
            barrier.wait()
            while True:
                response = http.post("/jobs/claim", json={"worker": f"c{index}"})
                if response.status_code == 204:
                    return
                if response.status_code != 200:
                    errors.append(response.text)
                    return
                lease = response.json()
                claimed.append((f"c{index}", lease["job"]["id"]))
                http.post(f"/jobs/{lease['job']['id']}/fail", json={
                    "lease_token": lease["lease_token"], "error": "done with it",
                    "retryable": False})

    threads = [threading.Thread(target=claimer, args=(i,)) for i in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert errors == []
    assert sorted(job for _, job in claimed) == sorted(ids)  # each exactly once
    with httpx.Client(base_url=servers[1].url, timeout=30) as http:
        items = http.get("/jobs", params={"limit": 500}).json()["items"]
    assert {j["status"] for j in items} == {"failed"} and {j["attempts"] for j in items} == {1}
