"""The service's domain errors: what a refused request means, without a word of HTTP.

The queue, the repository, the skills, validity and prediction modules raise these; one
exception handler of the app (gpdmp.service.http_errors) answers them, so the status codes are
chosen in one place::

    ServiceError
    ├── NotFound             404  no such skill, primitive, model version, evaluation
    │   └── JobNotFound      404  no such job
    ├── Conflict             409  the request clashes with what is stored
    │   └── QueueRefusal     409  a job's move refused by the queue (job, state, event, reason)
    │       ├── NotAllowed   409  the queue's table refuses this event in the job's state
    │       └── LeaseLost    409  the caller does not hold the job's current lease
    ├── Invalid              422  a field's value is refused: where (loc) and why (msg)
    └── Overloaded           503  not served within the overload bound; retry after a pause
"""

from __future__ import annotations

from collections.abc import Sequence


class ServiceError(Exception):
    """A request the service refuses; ``message`` says why, for the caller."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class NotFound(ServiceError):
    """What the request names does not exist (``what``, e.g. "skill 'x'")."""

    def __init__(self, what: str) -> None:
        super().__init__(f"{what} not found")
        self.what = what


class JobNotFound(NotFound):
    def __init__(self, job_id: int) -> None:
        super().__init__(f"job {job_id}")
        self.job_id = job_id


class Conflict(ServiceError):
    """The request is well formed but clashes with the stored state (a skill of that name
    exists, no model version to predict from yet, ...)."""


class QueueRefusal(Conflict):
    """A job's move refused by the queue: ``reason`` (the table's own words, or the lease
    check's) for ``event`` on a job in ``state``."""

    def __init__(self, job_id: int, reason: str, *, state: str | None = None,
                 event: str | None = None) -> None:
        super().__init__(f"job {job_id}: {reason}")
        self.job_id, self.reason, self.state, self.event = job_id, reason, state, event


class NotAllowed(QueueRefusal):
    """The queue's table (``gpdmp.service.jobs.TRANSITIONS``) refuses ``event`` in ``state``."""


class LeaseLost(QueueRefusal):
    """The lease token is not the job's current one: stale (the job was claimed again or its
    lease expired), wrong, or the job has no lease any more. Nothing was changed."""


class Invalid(ServiceError):
    """A refused value: ``loc`` names the field (e.g. ("body", "task", "length")), ``msg`` the
    reason, ``value`` the refused input (echoed when it can be, see http_errors)."""

    def __init__(self, loc: Sequence[str | int], msg: str, value: object = None) -> None:
        super().__init__(msg)
        self.loc, self.msg, self.value = tuple(loc), msg, value


class Overloaded(ServiceError):
    """The request waited its whole overload bound (GPDMP_OVERLOAD_WAIT_S) for a read session,
    the write lock or a baseline's fit, and is turned away rather than queued further;
    ``retry_after_s`` is when a retry is worth it."""

    def __init__(self, what: str, retry_after_s: int = 1) -> None:
        super().__init__(f"overloaded: {what}; retry after {retry_after_s} s")
        self.retry_after_s = retry_after_s
