"""``gpdmp-worker run | submit | status | cancel``: the learning-job queue from the command line.

Every command talks to a service by URL (``--service`` or ``GPDMP_SERVICE_URL``, default
http://127.0.0.1:8000) with its token (``--token`` or ``GPDMP_API_TOKEN``). Exit codes: 0 ok
(``submit --wait``: the job is done), 1 the service refused or could not be reached, 2 bad
input, 3 (``submit --wait``) the job ended without a primitive (failed, dead or cancelled), 130
(``submit --wait``) interrupted with Ctrl-C while following: the job goes on in the queue.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import time
from pathlib import Path

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

from gpdmp.constants import ENDED_STATUSES, JOB_STARTS, JOB_STATUSES, MAX_ROLLOUTS, METHODS
from gpdmp.logfmt import event
from gpdmp.worker.tasks import parse_task

EXIT_SERVICE = 1
EXIT_BAD_INPUT = 2
EXIT_NO_PRIMITIVE = 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a Ctrl-C
DEFAULT_SERVICE_URL = "http://127.0.0.1:8000"
ENDED = ENDED_STATUSES
log = logging.getLogger("gpdmp.worker")


class WorkerSettings(BaseSettings):
    """The worker's settings from the environment (prefix ``GPDMP_``)."""

    model_config = SettingsConfigDict(env_prefix="GPDMP_", extra="ignore")

    service_url: str = Field(default=DEFAULT_SERVICE_URL,
                             description="Base URL of the service the commands talk to.")
    api_token: SecretStr | None = Field(
        default=None, description="The service's API token (sent as 'Bearer <token>').")

    @property
    def token(self) -> str | None:
        value = self.api_token.get_secret_value().strip() if self.api_token else ""
        return value or None


def service_options(parser: argparse.ArgumentParser) -> None:
    """``--service URL`` and ``--token``, read by :func:`service_client`."""
    parser.add_argument("--service", metavar="URL",
                        help="service base URL (default GPDMP_SERVICE_URL or "
                             "http://127.0.0.1:8000)")
    parser.add_argument("--token", help="API token (default GPDMP_API_TOKEN)")


def environment_option(parser: argparse.ArgumentParser) -> None:
    """``--environment SKILL=MOD:ATTR``: a plugin for this run, beside the installed ones."""
    parser.add_argument("--environment", action="append", default=[], metavar="SKILL=MOD:ATTR",
                        help="an environment plugin for a skill, overriding an installed one "
                             "(repeatable)")


def add_parsers(sub) -> None:
    """Register run, submit, status and cancel on the ``gpdmp-worker`` subparsers."""
    run = sub.add_parser(
        "run", help="claim and run learning jobs from a service",
        description="Claim queued learning jobs from the service, learn each with PoWER in "
                    "the skill's environment (the installed plugins of the entry point group "
                    "gpdmp.environments, e.g. the MuJoCo ball-in-cup), heartbeat with "
                    "progress and post the primitive back. SIGTERM/SIGINT hands the current "
                    "job back and exits 0.")
    service_options(run)
    run.add_argument("--name", help="worker name shown on its jobs (default host-pid)")
    run.add_argument("--once", action="store_true",
                     help="run at most one job, then exit (none queued: exit at once)")
    run.add_argument("--skill", action="append", dest="skills", metavar="S",
                     help="claim only jobs of this skill (repeatable; default: every skill "
                          "this worker has an environment for)")
    environment_option(run)
    run.add_argument("--poll", type=float, default=2.0, metavar="SECONDS",
                     help="pause between claims while the queue is empty (default 2)")
    run.add_argument("--heartbeat", type=float, default=None, metavar="SECONDS",
                     help="heartbeat interval (default: a quarter of the lease, at most 5 s)")
    run.add_argument("--retry-for", type=float, default=120.0, metavar="SECONDS",
                     help="keep retrying a lost service this long (default 120)")
    run.add_argument("--plot", type=Path, metavar="DIR",
                     help="write each job's learning curve and trajectories (PNG) here")

    submit = sub.add_parser("submit", help="queue a learning job",
                            description="Queue a learning job: learn the primitive of one task.")
    service_options(submit)
    submit.add_argument("--length", type=float, help="string length l (m) of ball-in-cup")
    submit.add_argument("--task", action="append", default=[], metavar="NAME=VALUE",
                        help="a task parameter (repeatable; VALUE a number, or a,b,c for a "
                             "vector parameter), e.g. --task distance=1.2 --task height=0.3")
    submit.add_argument("--skill", help="skill (default: the service's default skill)")
    submit.add_argument("--init", choices=JOB_STARTS, default="auto",
                        help="starting policy (default %(default)s: the model's prediction when "
                             "the skill has primitives, else the demonstration)")
    submit.add_argument("--method", choices=METHODS, default="model",
                        help="estimator of the prediction when --init model (default model)")
    submit.add_argument("--alias", metavar="NAME",
                        help="start from the prediction of the model version this alias pins "
                             "(PUT /skills/{skill}/aliases/{alias}; --init model or auto)")
    submit.add_argument("--seed", type=int, default=0,
                        help="seed of the job's exploration and perturbations (default "
                             "%(default)s)")
    submit.add_argument("--max-rollouts", type=int, default=MAX_ROLLOUTS,
                        help="cap on PoWER exploration rollouts (default %(default)s)")
    submit.add_argument("--wait", action="store_true",
                        help="follow the job with a progress bar until it ends (Ctrl-C "
                             "stops following; the job goes on)")

    status = sub.add_parser("status", help="the queue at a glance, or one job")
    service_options(status)
    status.add_argument("job", nargs="?", type=int, help="a job id: show it in full")
    status.add_argument("--status", choices=JOB_STATUSES, dest="only",
                        help="only jobs in this state")
    status.add_argument("--limit", type=int, default=50,
                        help="list at most this many jobs, newest first (default %(default)s)")

    cancel = sub.add_parser("cancel", help="cancel a queued or running job")
    service_options(cancel)
    cancel.add_argument("job", type=int, help="the job id")


def service_url(args) -> str:
    """The service's base URL: ``--service``, else GPDMP_SERVICE_URL, else the default."""
    return getattr(args, "service", None) or WorkerSettings().service_url


def service_client(args, **options):
    """The service of ``--service`` / ``--token`` (else GPDMP_SERVICE_URL, GPDMP_API_TOKEN)."""
    from gpdmp.worker.client import ServiceClient

    settings = WorkerSettings()
    return ServiceClient(service_url(args), token=args.token or settings.token, **options)


def run(args: argparse.Namespace, handler=None) -> int:
    """Dispatch one of this module's commands (or ``handler``, e.g. gpdmp.worker.campaign_cli's
    run), with their errors' messages and exit codes; the exit code."""
    import httpx

    from gpdmp.worker.client import ServiceError

    try:
        if handler is None:
            handler = {"run": _run, "submit": _submit, "status": _status,
                       "cancel": _cancel}[args.command]
        return handler(args)
    except ValueError as exc:
        print(f"gpdmp-worker {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ServiceError as exc:
        print(f"gpdmp-worker {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT if exc.status == 422 else EXIT_SERVICE
    except httpx.HTTPError as exc:
        print(f"gpdmp-worker {args.command}: the service at {service_url(args)} is "
              f"unreachable: {exc} (start it with `gpdmp-service serve`, or point --service / "
              "GPDMP_SERVICE_URL at it)", file=sys.stderr)
        return EXIT_SERVICE


def _run(args) -> int:
    from gpdmp.worker import environment
    from gpdmp.worker.run import Worker, default_name

    extra = environment.parse_specs(args.environment)
    for flag, value in (("--poll", args.poll), ("--heartbeat", args.heartbeat)):
        if value is not None and not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{flag} must be a positive number of seconds, got {value}")
    environments = environment.Environments(environment.available(extra))
    if not environments.skills:
        raise ValueError(f"no environment plugin is installed (entry point group "
                         f"{environment.ENTRY_POINT_GROUP}) and none given with --environment")
    for skill in args.skills or environments.skills:
        try:  # a plugin that does not load must fail now, not after the first claim
            environments.plugin(skill)
        except KeyError as exc:
            raise ValueError(exc.args[0]) from None
    client = service_client(args, retry_for=max(0.0, args.retry_for))
    worker = Worker(client, environments, name=args.name or default_name(),
                    skills=args.skills, poll_seconds=args.poll,
                    heartbeat_seconds=args.heartbeat, plot_dir=args.plot)

    def _stop(signum, _frame) -> None:
        event(log, "worker_stopping", signal=signal.Signals(signum).name)
        worker.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    event(log, "worker_start", worker=worker.name, service=client.base_url,
          skills=worker.skills)
    try:
        count = worker.run(once=args.once)
    finally:
        environments.close()
        client.close()
    event(log, "worker_stop", worker=worker.name, jobs=count)
    return 0


def _submit(args) -> int:
    task = parse_task(args.task, args.length)
    with service_client(args) as client:
        job = client.submit_job(task, skill=args.skill, init=args.init, method=args.method,
                                seed=args.seed, max_rollouts=args.max_rollouts,
                                alias=args.alias)
        start = job["init"] if job.get("alias") is None else f"{job['init']} (alias {job['alias']})"
        print(f"queued job {job['id']}: {job['skill']} {job['task']} from {start}")
        if not args.wait:
            return 0
        try:
            job = follow(client, job["id"])
        except KeyboardInterrupt:  # stop following, not the job: say how to pick it up again
            print(f"\nstopped following job {job['id']}; it goes on in the queue: "
                  f"`gpdmp-worker status {job['id']}` shows it, `gpdmp-worker cancel "
                  f"{job['id']}` cancels it", file=sys.stderr)
            return EXIT_INTERRUPTED
        return report(client, job)


def follow(client, job_id: int, poll: float = 1.0, quiet: bool = False) -> dict:
    """Follow a job with a progress bar (rollouts, best return) until it ends; the last state."""
    from tqdm import tqdm

    job = client.job(job_id)
    bar = tqdm(total=job["max_rollouts"], unit="rollout", file=sys.stderr, disable=quiet,
               desc=f"job {job_id} {job['task']}")
    try:
        while True:
            progress = job["progress"] or {}
            bar.n = min(progress.get("rollouts", 0), job["max_rollouts"])
            best = progress.get("best")
            bar.set_postfix(status=job["status"], worker=job["worker"] or "-",
                            best="-" if best is None else f"{best:.3f}",
                            checks=progress.get("check_rollouts", 0), refresh=False)
            bar.refresh()
            if job["status"] in ENDED:
                return job
            time.sleep(poll)
            job = client.job(job_id)
    finally:
        bar.close()


def report(client, job: dict) -> int:
    """Print how a followed job ended; the exit code of ``submit --wait``."""
    progress = job["progress"] or {}
    if job["status"] != "done":
        print(f"job {job['id']} {job['status']} after {job['attempts']} attempts: "
              f"{job['error']}")
        return EXIT_NO_PRIMITIVE
    primitive = client.primitive(job["primitive_id"])
    model = client.model(job["skill"], version=job["version"])
    print(f"job {job['id']} done: {progress.get('rollouts')} rollouts "
          f"(+{progress.get('check_rollouts')} stop-test), reward {primitive['reward']:.3f}; "
          f"stored primitive {primitive['id']} {primitive['task']} -> model "
          f"v{model['version']} on {model['n_primitives']} primitives, orders {model['orders']}")
    return 0


def _status(args) -> int:
    with service_client(args) as client:
        if args.job is not None:
            job = client.job(args.job)
            progress = job.pop("progress") or {}
            curve = progress.pop("curve", [])
            for key, value in job.items():
                print(f"{key:>16}: {value}")
            print(f"{'progress':>16}: {progress} ({len(curve)} points of learning curve)")
            return 0
        page = client.jobs(status=args.only, limit=args.limit)
        counts: dict[str, int] = {}
        print(f"{'id':>5} {'status':<9} {'task':<18} {'init':<13} {'attempts':>8} "
              f"{'rollouts':>8} {'best':>6}  worker / result")
        for job in page["items"]:
            counts[job["status"]] = counts.get(job["status"], 0) + 1
            progress = job["progress"] or {}
            best = progress.get("best")
            init = job["init"] if job["init"] != "model" else f"model/{job['method']}"
            if job["status"] == "done":
                tail = f"primitive {job['primitive_id']} (v{job['version']})"
            elif job["status"] in ENDED:  # the first line of the error (a traceback follows)
                tail = (job["error"] or "").partition("\n")[0][:40]
            else:
                tail = job["worker"] or ""
            print(f"{job['id']:>5} {job['status']:<9} {str(job['task']):<18} {init:<13} "
                  f"{job['attempts']:>4}/{job['max_attempts']:<3} "
                  f"{progress.get('rollouts', 0):>8} "
                  f"{'-' if best is None else f'{best:.3f}':>6}  {tail}")
        print(", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "no jobs",
              "(more: --limit)" if page["next_after"] else "")
        return 0


def _cancel(args) -> int:
    with service_client(args) as client:
        job = client.cancel_job(args.job)
        print(f"job {job['id']} {job['status']}")
        return 0
