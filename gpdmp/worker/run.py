"""The worker loop: claim a job, fetch its starting policy, learn, heartbeat, post the result.

One :class:`Worker` per process (``gpdmp-worker run``). It needs the service's URL and token,
nothing else: every step goes over HTTP (``gpdmp.worker.client``). Per job:

1. ``POST /jobs/claim`` (only skills this worker has an environment for) -> a job and a lease;
2. the starting policy: the global model's prediction (``GET /predict`` with the job's
   method), the nearest stored primitive (``method=nearest``), or the skill's demonstration;
3. PoWER in the skill's environment (``gpdmp.worker.learn.learn``, the job's task dict handed to
   the environment as it came) behind the safety gate: the robot's limits are the plugin's
   (its definition's ``safety``), else the skill's as the service holds them; a start outside
   them fails the job before any rollout, exploration samples outside them are skipped and
   counted (``progress.skipped``); a heartbeat thread extends the lease every ``heartbeat_seconds``
   with the progress so far and hears of a cancellation;
4. ``POST /jobs/{id}/complete`` with the primitive when it converged, else ``fail``; the
   heartbeat goes on while that call is retried (a restarting service), until it is answered.

A validation job (``kind: validate``, a campaign's step) instead rolls out the predictions of
the model version ``params.version`` at each of ``params.tasks``, ``params.trials`` times, on
the environment's held-out stream ``params.heldout`` (``Environment.streams.heldout``: never a
draw the learner uses), and posts them as a validity evaluation with the job's id and lease
(``POST /model/validity``), which ends the job.

Stopping (SIGTERM/SIGINT, or :meth:`Worker.stop`): the current job is handed back at the
learner's next rollout (``fail`` with ``release``: queued again, the attempt not counted) and
the loop ends. A crash leaves the lease to expire; the service then queues the job again.

Each step logs one line (gpdmp.logfmt): ``job_claim``, ``job_start``, ``job_progress`` per
heartbeat (DEBUG), ``job_done`` or ``job_failed``/``job_released``, each with the
``request_id`` of the call it reports, which the service's lines of that call carry too.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpdmp.dmp import DMP
from gpdmp.logfmt import event
from gpdmp.safety import RobotLimits
from gpdmp.worker.client import ServiceClient, ServiceError
from gpdmp.worker.environment import (
    Environment,
    EnvironmentPlugin,
    Environments,
    robot_limits,
)
from gpdmp.worker.learn import Learned, check_policy, learn
from gpdmp.worker.tasks import task_text

log = logging.getLogger("gpdmp.worker")


class _Abort(Exception):
    """Raised from the learner's progress callback to leave PoWER early."""

    def __init__(self, why: str) -> None:
        super().__init__(why)
        self.why = why  # "cancelled" | "lease lost" | "stopping"


def default_name() -> str:
    return f"{socket.gethostname()}-{os.getpid()}"


@dataclass
class _Progress:
    """The learner's progress, shared between the learning thread and the heartbeat thread."""

    rollouts: int = 0
    check_rollouts: int = 0
    skipped: int = 0  # policies outside the robot's limits, not executed (not rollouts)
    last: float | None = None
    best: float | None = None
    curve: list[dict[str, Any]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def record(self, record: dict) -> None:
        with self.lock:
            self.rollouts = int(record["rollouts"])
            self.check_rollouts = int(record.get("check_rollouts", self.check_rollouts))
            self.skipped = int(record.get("skipped", self.skipped))
            self.last, self.best = float(record["return"]), float(record["best"])
            self.curve.append({"rollout": self.rollouts, "return": self.last, "best": self.best,
                               "skipped": self.skipped})

    def snapshot(self) -> dict[str, Any]:
        with self.lock:
            return {"rollouts": self.rollouts, "check_rollouts": self.check_rollouts,
                    "skipped": self.skipped, "return": self.last, "best": self.best,
                    "curve": list(self.curve)}

    def skipped_by_rollout(self, n: int) -> list[int]:
        """Per rollout 1..n the samples skipped so far, as of the batch it was part of (the
        learner reports once per batch: PoWER's first 11 rollouts are one)."""
        with self.lock:
            marks = [(int(p["rollout"]), int(p["skipped"])) for p in self.curve]
        out, k = [], 0
        for i in range(1, n + 1):
            while k < len(marks) and marks[k][0] < i:
                k += 1
            out.append(marks[k][1] if k < len(marks) else self.skipped)
        return out


class _Heartbeat(threading.Thread):
    """Extends the lease every ``interval`` s with the latest progress until stopped."""

    def __init__(self, client: ServiceClient, job_id: int, token: str, progress: _Progress,
                 interval: float) -> None:
        super().__init__(name=f"heartbeat-{job_id}", daemon=True)
        self.client, self.job_id, self.token = client, job_id, token
        self.progress, self.interval = progress, interval
        self.start_version: int | None = None
        self.abort: str | None = None  # set when the job was cancelled or the lease is gone
        self._stop_event = threading.Event()

    def beat(self) -> None:
        try:
            answer = self.client.heartbeat(self.job_id, self.token, self.progress.snapshot(),
                                           self.start_version)
        except ServiceError as exc:
            if exc.status in (404, 409):  # the lease expired and someone else may hold it
                event(log, "job_heartbeat_refused", logging.WARNING, job=self.job_id,
                      status=exc.status, error=str(exc.detail),
                      request_id=self.client.request_id)
                self.abort = "lease lost"
                return
            self._failed(exc)
            return
        except Exception as exc:  # noqa: BLE001 (the service unreachable beyond the retries)
            self._failed(exc)
            return
        if log.isEnabledFor(logging.DEBUG):
            snapshot = self.progress.snapshot()
            event(log, "job_progress", logging.DEBUG, job=self.job_id,
                  rollouts=snapshot["rollouts"], reward=snapshot["return"],
                  best=snapshot["best"], cancelled=answer["cancelled"],
                  request_id=self.client.request_id)
        if answer["cancelled"]:
            self.abort = "cancelled"

    def _failed(self, exc: Exception) -> None:
        # Not fatal: the next beat tries again while the lease lasts.
        event(log, "job_heartbeat_failed", logging.WARNING, job=self.job_id, error=str(exc),
              request_id=self.client.request_id)

    def run(self) -> None:
        while not self._stop_event.wait(self.interval):
            self.beat()
            if self.abort:
                return

    def stop(self) -> None:
        self._stop_event.set()
        self.join(timeout=self.interval + 60)


class Worker:
    """Claims and runs learning jobs of a service.

    Parameters
    ----------
    client : ServiceClient
        The service (with ``retry_for`` > 0 the worker rides out restarts).
    environments : Environments
        The robots or simulators, by skill name; only their skills are claimed.
    name : str
        Shown as the job's ``worker``.
    skills : list[str] or None
        Claim only these (default: every skill with an environment).
    poll_seconds : float
        Pause between claims while the queue is empty.
    heartbeat_seconds : float or None
        Default: a quarter of the lease, at most 5 s.
    plot_dir : Path or None
        Write each learned job's learning curve and trajectories here (PNG).
    """

    # The kinds of job this worker runs (claims send them: a worker from before validation
    # jobs claims learn jobs only).
    KINDS = ["learn", "validate"]

    def __init__(self, client: ServiceClient, environments: Environments, *, name: str,
                 skills: list[str] | None = None, poll_seconds: float = 2.0,
                 heartbeat_seconds: float | None = None, plot_dir: Path | None = None) -> None:
        self.client, self.environments, self.name = client, environments, name
        self.skills = skills or environments.skills
        self.poll_seconds, self.heartbeat_seconds = poll_seconds, heartbeat_seconds
        self.plot_dir = plot_dir
        self._stopping = threading.Event()

    def stop(self) -> None:
        """Hand the current job back at the next rollout and end the loop (signal-safe)."""
        self._stopping.set()

    def run(self, once: bool = False) -> int:
        """Claim and run jobs until stopped; ``once``: at most one job. -> jobs run."""
        count = 0
        while not self._stopping.is_set():
            lease = self.client.claim(self.name, self.skills, self.KINDS)
            if lease is None:
                if once:
                    break
                self._stopping.wait(self.poll_seconds)
                continue
            self.run_job(lease)
            count += 1
            if once:
                break
        return count

    def run_job(self, lease: dict) -> str:
        """Run one claimed job to its end. -> "done" | "failed" | "cancelled" | "released" |
        "lease lost"."""
        job, token = lease["job"], lease["lease_token"]
        job_id = job["id"]
        event(log, "job_claim", job=job_id, skill=job["skill"], task=job["task"],
              init=job["init"] if job["init"] != "model" else f"model/{job['method']}",
              seed=job["seed"], attempts=job["attempts"], max_attempts=job["max_attempts"],
              worker=self.name, request_id=self.client.request_id)
        progress = _Progress()
        interval = self.heartbeat_seconds or min(5.0, float(lease["lease_seconds"]) / 4)
        beat = _Heartbeat(self.client, job_id, token, progress, interval)

        def on_rollout(record: dict) -> None:
            progress.record(record)
            if beat.abort:
                raise _Abort(beat.abort)
            if self._stopping.is_set():
                raise _Abort("stopping")

        beat.start()
        run = self._validate_and_report if job.get("kind") == "validate" else self._learn_and_report
        try:
            outcome = run(job, token, beat, on_rollout, progress)
        except _Abort as abort:
            outcome = self._aborted(job_id, token, abort.why)
        except Exception as exc:  # noqa: BLE001 (any error of one job must not kill the loop)
            event(log, "job_error", logging.ERROR, job=job_id, error=f"{type(exc).__name__}: {exc}",
                  rollouts=progress.snapshot()["rollouts"])
            self._fail(job_id, token, f"{type(exc).__name__}: {exc}\n"
                       + traceback.format_exc(limit=5), retryable=True)
            outcome = "failed"
        finally:
            beat.stop()
        return outcome

    def _learn_and_report(self, job: dict, token: str, beat: _Heartbeat, on_rollout,
                          progress: _Progress) -> str:
        job_id, skill = job["id"], job["skill"]
        plugin = self.environments.plugin(skill)
        environment = self.environments.get(skill)
        try:
            environment.check_task(job["task"])
        except ValueError as exc:  # the physics cannot run it: every attempt would fail alike
            self._fail(job_id, token, f"the environment cannot run this task: {exc}",
                       retryable=False)
            return "failed"
        try:
            limits = self._limits(skill, plugin)
            start, start_version = self._start(job, plugin)
            environment.check_config(start.config)
            # The gate before anything moves: a start outside the robot's limits ends the job
            # here (UnsafePolicy is a ValueError: not retryable, the same start would come).
            check_policy(start.config, start.weights, limits)
            event(log, "job_start", job=job_id, skill=skill, start_version=start_version,
                  max_rollouts=job["max_rollouts"],
                  # the prediction's call; the demonstration needs none
                  request_id=None if start_version is None else self.client.request_id)
        except (ServiceError, ValueError) as exc:
            if isinstance(exc, ServiceError) and exc.status >= 500:
                raise  # the service is in trouble, not the job: the attempt is retried
            # Nothing to start from (409: no primitives yet) or a policy this environment
            # cannot run: a retry would meet the same, so the job ends here.
            error = exc.detail if isinstance(exc, ServiceError) else str(exc)
            self._fail(job_id, token, f"no usable starting policy: {error}", retryable=False)
            return "failed"
        beat.start_version = start_version
        beat.beat()  # report the start at once
        if beat.abort:
            raise _Abort(beat.abort)
        learned = learn(environment, start, job["task"], seed=job["seed"],
                        max_rollouts=job["max_rollouts"], progress=on_rollout, limits=limits)
        final = progress.snapshot()
        skipped = progress.skipped_by_rollout(len(learned.curve))
        final.update(rollouts=learned.rollouts, check_rollouts=learned.check_rollouts,
                     skipped=learned.skipped,
                     curve=[{"rollout": i, "return": r, "best": b, "skipped": s}
                            for (i, r, b), s in zip(learned.curve, skipped, strict=True)])
        # The heartbeat goes on until the final call has its answer (run_job stops it): a
        # complete retried across service restarts outlived its lease without it and was
        # refused, and the job was learned again (issue 19). A beat landing after the complete
        # is refused (409, the lease is gone), which changes nothing.
        if self.plot_dir is not None:
            self._plot(plugin, environment, start, learned)
        if not learned.converged:
            error = (f"not converged within {job['max_rollouts']} rollouts (final reward "
                     f"{learned.reward:.3f}, success {learned.success}, valid {learned.valid}, "
                     f"{learned.skipped} samples outside the robot's limits skipped)")
            self._fail(job_id, token, error, retryable=False, progress=final,
                       reward=learned.reward)
            return "failed"
        try:
            done = self.client.complete(job_id, token, DMP(learned.config, learned.weights),
                                        reward=learned.reward, progress=final)
        except ServiceError as exc:
            if exc.status == 409:  # cancelled meanwhile, or the lease expired and was reclaimed
                event(log, "job_refused", logging.WARNING, job=job_id, status=exc.status,
                      error=str(exc.detail), request_id=self.client.request_id)
                return "cancelled" if "cancelled" in str(exc.detail) else "lease lost"
            if 400 <= exc.status < 500:  # e.g. a weight beyond the skill's limit: a rerun of
                # the same seed would learn the same primitive and be refused again
                self._fail(job_id, token, f"the service refused the primitive: {exc.detail}",
                           retryable=False, progress=final, reward=learned.reward)
                return "failed"
            raise
        version = done["model_version"]
        event(log, "job_done", job=job_id, skill=skill, rollouts=learned.rollouts,
              check_rollouts=learned.check_rollouts, reward=learned.reward,
              primitive=done["primitive"]["id"], version=version["version"],
              orders=version["orders"], request_id=self.client.request_id)
        return "done"

    def _limits(self, skill: str, plugin: EnvironmentPlugin) -> RobotLimits | None:
        """The robot's limits: the plugin's own (its definition's ``safety``: the robot knows
        them best), else the skill's as the service holds them; None if neither declares any."""
        return robot_limits(plugin.definition) or robot_limits(self.client.skill(skill))

    def _validate_and_report(self, job: dict, token: str, beat: _Heartbeat, on_rollout,
                             progress: _Progress) -> str:
        """Roll out the pinned version's predictions at the job's tasks on held-out draws and
        post them as a validity evaluation (which ends the job)."""
        from gpdmp.dmp import parse_weights
        from gpdmp.worker.heldout import measure

        job_id, skill, params = job["id"], job["skill"], job["params"]
        environment = self.environments.get(skill)
        try:
            for task in params["tasks"]:
                environment.check_task(task)
            config = self.client.dmp_config(skill)
            environment.check_config(config)
        except ValueError as exc:  # every attempt would meet the same
            self._fail(job_id, token, f"the environment cannot run this validation: {exc}",
                       retryable=False)
            return "failed"
        seed = environment.streams.heldout(int(params["heldout"]))
        event(log, "job_start", job=job_id, skill=skill, kind="validate",
              version=params["version"], tasks=len(params["tasks"]), trials=params["trials"])

        def weights_at(task: dict):  # -> [D, N]; between tasks: hear of a cancellation
            if beat.abort:
                raise _Abort(beat.abort)
            if self._stopping.is_set():
                raise _Abort("stopping")
            pred = self.client.predict(skill, task, params["method"], version=params["version"])
            return parse_weights(config, pred["weights"])

        # The safety gate before any validation rollout: a predicted policy outside the
        # robot's limits is never executed; its task is in the evaluation as not run (trials 0,
        # ``unsafe``: not valid), so the campaign goes on learning (issue 17).
        unsafe: list[tuple[dict, str]] = []
        results = measure(environment, config, weights_at, params["tasks"],
                          int(params["trials"]), seed, quiet=True,
                          limits=self._limits(skill, self.environments.plugin(skill)),
                          unsafe=unsafe, curtail=params.get("curtail"))
        for task, why in unsafe:
            event(log, "validation_unsafe", logging.WARNING, job=job_id, task=task_text(task),
                  why=why.splitlines()[0][:200])
        try:
            stored = self.client.post_validity({
                "skill": skill, "version": params["version"], "method": params["method"],
                "seed": seed, "results": results, "job_id": job_id, "lease_token": token})
        except ServiceError as exc:
            if exc.status == 409:  # cancelled meanwhile, or the lease expired and was reclaimed
                event(log, "job_refused", logging.WARNING, job=job_id, status=exc.status,
                      error=str(exc.detail), request_id=self.client.request_id)
                return "cancelled" if "cancelled" in str(exc.detail) else "lease lost"
            if 400 <= exc.status < 500:  # the same trials would be refused again
                self._fail(job_id, token, f"the service refused the evaluation: {exc.detail}",
                           retryable=False)
                return "failed"
            raise
        event(log, "job_done", job=job_id, skill=skill, kind="validate",
              validity=stored["id"], version=params["version"],
              successes=sum(r["successes"] for r in results),
              trials=sum(r["trials"] for r in results), request_id=self.client.request_id)
        return "done"

    def _start(self, job: dict, plugin: EnvironmentPlugin) -> tuple[DMP, int | None]:
        """The starting policy and the model version it came from (None: demonstration)."""
        if job["init"] == "demonstration":
            return plugin.demonstration(), None
        method = "nearest" if job["init"] == "nearest" else job["method"]
        dmp, prediction = self.client.predicted_dmp(job["skill"], job["task"], method,
                                                    alias=job.get("alias"))
        return dmp, prediction["version"]

    def _aborted(self, job_id: int, token: str, why: str) -> str:
        if why == "stopping":
            self._fail(job_id, token, "handed back: the worker stopped", release=True)
            return "released"
        event(log, "job_stopped", job=job_id, why=why)
        return why

    def _fail(self, job_id: int, token: str, error: str, *, retryable: bool = True,
              release: bool = False, progress: dict | None = None,
              reward: float | None = None) -> None:
        try:
            self.client.fail(job_id, token, error, retryable=retryable, release=release,
                             progress=progress)
            event(log, "job_released" if release else "job_failed",
                  logging.INFO if release else logging.WARNING, job=job_id,
                  retryable=None if release else retryable, error=error.splitlines()[0],
                  rollouts=(progress or {}).get("rollouts"), reward=reward,
                  request_id=self.client.request_id)
        except Exception as exc:  # noqa: BLE001 (the lease then expires and the job is requeued)
            event(log, "job_fail_unreported", logging.WARNING, job=job_id, error=str(exc),
                  request_id=self.client.request_id)

    def _plot(self, plugin: EnvironmentPlugin, environment: Environment, start: DMP,
              learned: Learned) -> None:
        # Lazy: matplotlib loads only in a worker started with --plot.
        from gpdmp.worker import plots

        assert self.plot_dir is not None  # called only with a plot directory
        try:
            self.plot_dir.mkdir(parents=True, exist_ok=True)
            plots.primitive_figures(plugin, environment, start, learned, self.plot_dir)
        except Exception as exc:  # noqa: BLE001 (a figure must never cost the result)
            event(log, "plots_failed", logging.WARNING, task=learned.task, error=str(exc))

