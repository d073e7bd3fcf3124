"""HTTP client of the primitive database service, as the worker uses it (httpx).

Errors from the service (4xx/5xx) raise `ServiceError` with the service's own message, so a
command line can print it as it is. With ``retry_for`` > 0 a lost connection, a timeout or a
503/502/504 is retried with exponential backoff and full jitter for up to that many seconds
(a worker rides out a restarting service; every call it retries is idempotent: heartbeats,
claims that were not answered expire, completes with the same lease return the same answer).

Every call sends a fresh ``X-Request-ID`` (its retries the same one), which the service logs
on each of its lines for it; :attr:`ServiceClient.request_id` is the last one this thread sent,
for the worker's own line about the call, so the two sides' lines can be matched.
"""

from __future__ import annotations

import itertools
import logging
import random
import threading
import time
import uuid
from typing import TYPE_CHECKING, Any

import httpx

from gpdmp.constants import MAX_ROLLOUTS
from gpdmp.logfmt import event

# gpdmp.dmp (numpy and scipy, ~4 s cold) only where a DMP is built: `gpdmp-worker status`,
# `submit` and `cancel` need none of it (tests/worker/test_cli.py checks).
if TYPE_CHECKING:
    from gpdmp.dmp import DMP, DMPConfig

log = logging.getLogger("gpdmp.worker")
RETRY_STATUS = frozenset({502, 503, 504})
BACKOFF_BASE, BACKOFF_CAP = 0.25, 10.0  # s


class ServiceError(RuntimeError):
    """The service answered with an error status; ``status`` and ``detail`` as it sent them."""

    def __init__(self, status: int, detail: Any) -> None:
        super().__init__(f"service answered {status}: {detail}")
        self.status = status
        self.detail = detail

    def __reduce__(self):  # picklable, so it crosses process pools (the experiments) intact
        return type(self), (self.status, self.detail)


class ServiceClient:
    """Thin synchronous client: ``ServiceClient("http://127.0.0.1:8000", token=None)``."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 30.0,
                 retry_for: float = 0.0) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        # Idle connections are dropped after 1 s, before the server's keep-alive timeout
        # (GPDMP_TIMEOUT_KEEP_ALIVE_S, 5 s) closes them: a heartbeat every 5 s would otherwise
        # often go out on a connection the server is closing at that moment.
        self._http = httpx.Client(base_url=base_url, headers=headers, timeout=timeout,
                                  limits=httpx.Limits(keepalive_expiry=1.0))
        self.base_url = base_url
        self.retry_for = retry_for
        self._sent = threading.local()  # the heartbeat thread calls too

    @property
    def request_id(self) -> str | None:
        """The ``X-Request-ID`` of this thread's last call."""
        return getattr(self._sent, "request_id", None)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> ServiceClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        deadline = time.monotonic() + self.retry_for
        self._sent.request_id = request_id = uuid.uuid4().hex
        kwargs["headers"] = {**(kwargs.get("headers") or {}), "X-Request-ID": request_id}
        for attempt in itertools.count():
            try:
                response = self._http.request(method, path, **kwargs)
                if response.status_code not in RETRY_STATUS or time.monotonic() > deadline:
                    return response
                reason = f"HTTP {response.status_code}"
            except httpx.TransportError as exc:
                if time.monotonic() > deadline:
                    raise
                reason = f"{type(exc).__name__}: {exc}"
            # Full jitter: many workers that lost the service at once do not return in step.
            pause = random.uniform(0, min(BACKOFF_CAP, BACKOFF_BASE * 2 ** min(attempt, 10)))
            event(log, "retry", logging.WARNING, method=method, path=path, reason=reason,
                  pause_s=round(pause, 1), request_id=request_id)
            time.sleep(min(pause, max(0.0, deadline - time.monotonic()) + 0.01))
        raise AssertionError("unreachable: itertools.count() does not end")

    def _call(self, method: str, path: str, **kwargs: Any) -> Any:
        response = self._request(method, path, **kwargs)
        if response.status_code == 204:
            return None
        if response.is_error:
            try:
                detail = response.json().get("detail", response.text)
            except ValueError:
                detail = response.text
            raise ServiceError(response.status_code, detail)
        return response.json()

    def health(self) -> dict:
        return self._call("GET", "/health")

    def skill(self, name: str) -> dict:
        return self._call("GET", f"/skills/{name}")

    def dmp_config(self, skill: str) -> DMPConfig:
        """The skill's DMP configuration, which every stored primitive shares."""
        from gpdmp.dmp import DMPConfig

        return DMPConfig.from_dict(self.skill(skill)["dmp"])

    def post_primitive(self, skill: str, task: dict, dmp: DMP, *, source: str = "learned",
                       reward: float | None = None, rollouts: int | None = None,
                       idempotency_key: str | None = None) -> dict:
        """Store a primitive; returns the service's answer (primitive + new model version)."""
        body = {"skill": skill, "task": task, "weights": dmp.to_dict()["weights"],
                "source": source, "reward": reward, "rollouts": rollouts}
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._call("POST", "/primitives", json=body, headers=headers)

    def primitives_at(self, skill: str, task: dict[str, float]) -> list[dict]:
        """Stored (not retracted) primitives whose scalar task parameters equal ``task``."""
        params: dict[str, Any] = {"skill": skill, "limit": 500}
        for name, value in task.items():
            params[f"{name}_min"] = params[f"{name}_max"] = value
        return self._call("GET", "/primitives", params=params)["items"]

    def predict(self, skill: str, task: dict, method: str = "model",
                version: int | None = None, alias: str | None = None) -> dict:
        params = {"skill": skill, "method": method, **task}
        if version is not None:
            params["version"] = version
        if alias is not None:
            params["alias"] = alias
        return self._call("GET", "/predict", params=params)

    def predicted_dmp(self, skill: str, task: dict, method: str = "model",
                      config: DMPConfig | None = None,
                      alias: str | None = None) -> tuple[DMP, dict]:
        """The predicted starting policy as a DMP, and the raw prediction; ``config`` is the
        skill's DMP config if the caller has it already (else it is fetched); ``alias``: the
        version that alias pins (else the current one)."""
        from gpdmp.dmp import DMP, parse_weights

        pred = self.predict(skill, task, method, alias=alias)
        config = config if config is not None else self.dmp_config(skill)
        return DMP(config, parse_weights(config, pred["weights"])), pred

    def model(self, skill: str, version: int | None = None) -> dict:
        params = {"skill": skill} if version is None else {"skill": skill, "version": version}
        return self._call("GET", "/model", params=params)

    def model_history(self, skill: str) -> list[dict]:
        return self._call("GET", "/model/history", params={"skill": skill,
                                                           "limit": 1000})["items"]

    def primitive(self, primitive_id: int) -> dict:
        return self._call("GET", f"/primitives/{primitive_id}")

    def create_skill(self, definition: dict) -> dict:
        """Register a skill (``POST /skills``, the body of ``assets/skills/*.json``)."""
        return self._call("POST", "/skills", json=definition)

    def primitives(self, skill: str) -> list[dict]:
        """Every stored (not retracted) primitive of ``skill``, in id order (all pages)."""
        items: list[dict] = []
        params: dict[str, Any] = {"skill": skill, "limit": 500}
        while True:
            page = self._call("GET", "/primitives", params=params)
            items.extend(page["items"])
            if page["next_after"] is None:
                return items
            params["after"] = page["next_after"]

    # ---- learning jobs: the user's side ------------------------------------------------------

    def submit_job(self, task: dict, *, skill: str | None = None, init: str = "auto",
                   method: str = "model", seed: int = 0, max_rollouts: int = MAX_ROLLOUTS,
                   idempotency_key: str | None = None, alias: str | None = None) -> dict:
        """Queue a learning job (``POST /jobs``); returns the job."""
        body: dict[str, Any] = {"task": task, "init": init, "method": method, "seed": seed,
                                "max_rollouts": max_rollouts}
        if alias is not None:
            body["alias"] = alias
        if skill is not None:
            body["skill"] = skill
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._call("POST", "/jobs", json=body, headers=headers)

    def job(self, job_id: int) -> dict:
        return self._call("GET", f"/jobs/{job_id}")

    def jobs(self, *, status: str | None = None, skill: str | None = None,
             after: int | None = None, limit: int = 100) -> dict:
        """One page of jobs: ``{"items": [...], "next_after": id or None}``."""
        params = {k: v for k, v in (("status", status), ("skill", skill), ("after", after))
                  if v is not None}
        return self._call("GET", "/jobs", params={**params, "limit": limit})

    def cancel_job(self, job_id: int) -> dict:
        return self._call("POST", f"/jobs/{job_id}/cancel")

    # ---- learning jobs: the worker's side ----------------------------------------------------

    def claim(self, worker: str, skills: list[str] | None = None,
              kinds: list[str] | None = None) -> dict | None:
        """A job and its lease (``job``, ``lease_token``, ``lease_expires_at``,
        ``lease_seconds``), or None when nothing is queued. ``kinds``: default learn only."""
        body: dict[str, Any] = {"worker": worker}
        if skills:
            body["skills"] = skills
        if kinds:
            body["kinds"] = kinds
        return self._call("POST", "/jobs/claim", json=body)

    def heartbeat(self, job_id: int, lease_token: str, progress: dict | None = None,
                  start_version: int | None = None) -> dict:
        body: dict[str, Any] = {"lease_token": lease_token}
        if progress is not None:
            body["progress"] = progress
        if start_version is not None:
            body["start_version"] = start_version
        return self._call("POST", f"/jobs/{job_id}/heartbeat", json=body)

    def complete(self, job_id: int, lease_token: str, dmp: DMP, *, reward: float | None,
                 progress: dict) -> dict:
        body = {"lease_token": lease_token, "weights": dmp.to_dict()["weights"],
                "reward": reward, "progress": progress}
        return self._call("POST", f"/jobs/{job_id}/complete", json=body)

    def fail(self, job_id: int, lease_token: str, error: str, *, retryable: bool = True,
             release: bool = False, progress: dict | None = None) -> dict:
        body = {"lease_token": lease_token, "error": error[:4000], "retryable": retryable,
                "release": release}
        if progress is not None:
            body["progress"] = progress
        return self._call("POST", f"/jobs/{job_id}/fail", json=body)

    # ---- validity evaluations (gpdmp-worker validate) -------------------------------------------

    def post_validity(self, body: dict) -> dict:
        """POST /model/validity: store a validity evaluation; returns it with its id."""
        return self._call("POST", "/model/validity", json=body)

    # ---- campaigns ----

    def start_campaign(self, body: dict, idempotency_key: str | None = None) -> dict:
        """POST /campaigns: -> the campaign (202), its first steps queued."""
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._call("POST", "/campaigns", json=body, headers=headers)

    def campaign(self, campaign_id: int) -> dict:
        return self._call("GET", f"/campaigns/{campaign_id}")

    def campaigns(self, *, status: str | None = None, limit: int = 100) -> list[dict]:
        """The first page of campaigns (newest last)."""
        params: dict[str, Any] = {"limit": limit}
        if status:
            params["status"] = status
        return self._call("GET", "/campaigns", params=params)["items"]

    def cancel_campaign(self, campaign_id: int) -> dict:
        return self._call("POST", f"/campaigns/{campaign_id}/cancel")
