"""The worker keeps a job's lease alive while its complete is retried (a restarting service).

A unit test of the worker's loop against a fake transport (httpx.MockTransport): the service
answers the complete 503 for a while, as a restarting one does, and heartbeats meanwhile.
Issue 19: a complete retried across two restarts for 38 s outlived its 20 s lease (no
heartbeat went out once learning had ended), was refused 409, and the job was learned again.
"""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import httpx
import numpy as np

from gpdmp.dmp import DMP, DMPConfig
from gpdmp.worker import client as client_module
from gpdmp.worker import run as run_module
from gpdmp.worker.client import ServiceClient
from gpdmp.worker.learn import Learned
from gpdmp.worker.run import Worker

CONFIG = DMPConfig(dims=("y", "z"), duration=1.0, start=(0.0, 0.0), goal=(0.1, 0.1),
                   n_kernels=5)
RESTART_S = 0.6  # the complete is answered 503 this long after its first attempt


class _Service:
    """The service's side of the calls one job makes, with a restart during its complete."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.first_complete: float | None = None
        self.beats_while_completing = 0
        self.completes = 0

    def __call__(self, request: httpx.Request) -> httpx.Response:
        path = request.url.path
        with self.lock:
            if path.endswith("/heartbeat"):
                if self.first_complete is not None:
                    self.beats_while_completing += 1
                return httpx.Response(200, json={"cancelled": False, "lease_expires_at": "x"})
            if path.endswith("/complete"):
                self.completes += 1
                now = time.monotonic()
                if self.first_complete is None:
                    self.first_complete = now
                if now - self.first_complete < RESTART_S:
                    return httpx.Response(503, headers={"Retry-After": "1"},
                                          json={"detail": "restarting"})
                return httpx.Response(200, json={
                    "primitive": {"id": 7}, "model_version": {"version": 3, "orders": {}}})
            if path == "/skills/ball-in-cup":  # the safety gate's limits: none declared
                return httpx.Response(200, json={"name": "ball-in-cup", "safety": None})
        return httpx.Response(404, json={"detail": f"unexpected {path}"})


def _learned(*_args, **_kwargs) -> Learned:
    return Learned(config=CONFIG, weights=np.zeros((2, 5)), task={"length": 0.4}, reward=0.9,
                   success=True, converged=True, rollouts=12, check_rollouts=3,
                   curve=[(11, 0.5, 0.5), (12, 0.9, 0.9)], seed=0)


def test_heartbeats_go_on_while_a_complete_is_retried(monkeypatch):
    monkeypatch.setattr(run_module, "learn", _learned)
    monkeypatch.setattr(client_module, "BACKOFF_BASE", 0.02)
    monkeypatch.setattr(client_module, "BACKOFF_CAP", 0.1)
    service = _Service()
    client = ServiceClient("http://service", retry_for=10.0)
    client._http = httpx.Client(base_url="http://service", transport=httpx.MockTransport(service))
    environment = SimpleNamespace(check_task=lambda task: None, check_config=lambda config: None)
    plugin = SimpleNamespace(demonstration=lambda: DMP(CONFIG, np.zeros((2, 5))),
                             definition=None)
    environments = SimpleNamespace(skills=["ball-in-cup"], plugin=lambda skill: plugin,
                                   get=lambda skill: environment)
    worker = Worker(client, environments, name="w", heartbeat_seconds=0.05)  # type: ignore[arg-type]
    job = {"id": 1, "skill": "ball-in-cup", "task": {"length": 0.4}, "init": "demonstration",
           "method": "model", "seed": 0, "max_rollouts": 100, "attempts": 1, "max_attempts": 3}
    outcome = worker.run_job({"job": job, "lease_token": "t", "lease_seconds": 0.4})
    assert outcome == "done"
    assert service.completes > 1  # it was retried
    # A lease of 0.4 s survives a 0.6 s restart only if heartbeats go out meanwhile.
    assert service.beats_while_completing >= 3, service.beats_while_completing
