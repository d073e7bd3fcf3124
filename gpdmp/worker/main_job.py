"""The main job on the embedded default: a local service on SQLite, a local worker process, and
the paper's incremental sequence through the job queue.

``python -m gpdmp.worker.main_job`` (what ``make main-job`` runs):

1. starts ``gpdmp-service serve`` on a free loopback port over the default SQLite file
   (``data/gpdmp.sqlite3``; the service migrates it itself; its log: ``data/service.log``) and
   one worker process (``gpdmp-worker run``) pointed at it by URL;
2. queues the paper's sequence one job at a time, each once the previous one has ended:
   0.37 m from the demonstration, then 0.34, 0.33 and 0.40 m, each starting from the global
   model's prediction (``init: auto``, which is the model once a primitive is stored);
   follows each job's progress (rollouts, best return);
   the worker learns it with PoWER in MuJoCo and posts the primitive back, so the service
   refits and reselects the model on every insert;
3. ends with the database's primitives, the orders of every model version and the model's
   prediction for an unseen length; writes each primitive's JSON and the worker's figures
   under ``out/main-job/``; stops the worker and the service.

Running it again resumes: lengths the database already holds are not learned again, and a job
still queued or running for a length (an interrupted run) is followed instead of queued twice.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx

from gpdmp.constants import DEFAULT_SKILL, MAX_JOB_ROLLOUTS, MAX_ROLLOUTS
from gpdmp.worker.client import ServiceClient, ServiceError
from gpdmp.worker.local import local_service, start_worker, stop_process

SKILL = DEFAULT_SKILL
SEQUENCE = (0.37, 0.34, 0.33, 0.40)
UNSEEN = 0.36


@contextlib.contextmanager
def local_worker(url: str, log_path: Path, *, name: str = "local-worker",
                 plot_dir: Path | None = None, extra: tuple[str, ...] = ()
                 ) -> Iterator[subprocess.Popen]:
    """Run ``python -m gpdmp.worker run --service URL`` in a subprocess, logging to ``log_path``;
    stopped with SIGTERM (it hands a running job back) when the block ends."""
    args = ["--poll", "0.5", *extra, *(["--plot", str(plot_dir)] if plot_dir else [])]
    proc = start_worker(url, name, log_path, *args, env={"GPDMP_SERVICE_URL": url})
    try:
        yield proc
    finally:
        stop_process(proc, grace=30.0)


def _job_for(client: ServiceClient, length: float) -> dict | None:
    """A queued or running job of this length (left by an interrupted run), if any."""
    for status in ("running", "queued"):
        for job in client.jobs(status=status, skill=SKILL, limit=500)["items"]:
            if job["task"] == {"length": length}:
                return job
    return None


def run_sequence(client: ServiceClient, out: Path, *, seed: int, max_rollouts: int,
                 quiet: bool = False) -> list[dict]:
    """Queue the sequence one job at a time and follow each; the jobs that ran."""
    from gpdmp.worker.jobs_cli import follow

    ran = []
    for i, length in enumerate(SEQUENCE):
        task = {"length": length}
        known = client.primitives_at(SKILL, task)
        if known:
            print(f"\nl = {length} m: already stored as primitive {known[0]['id']}")
            continue
        job = _job_for(client, length)
        if job is None:
            # "auto": the model's prediction, or the demonstration should no earlier job have
            # stored a primitive (a start needing one would be refused at submit).
            init = "demonstration" if i == 0 else "auto"
            job = client.submit_job(task, skill=SKILL, init=init, seed=seed,
                                    max_rollouts=max_rollouts)
            print(f"\nl = {length} m: queued job {job['id']} (start: {job['init']})")
        else:
            print(f"\nl = {length} m: following job {job['id']} of an earlier run")
        job = follow(client, job["id"], quiet=quiet)
        ran.append(job)
        progress = job["progress"] or {}
        start = ("the demonstration" if job["start_version"] is None
                 else f"model v{job['start_version']}")
        if job["status"] != "done":
            print(f"  job {job['id']} {job['status']} (from {start}): {job['error']}")
            continue
        primitive = client.primitive(job["primitive_id"])
        (out / f"primitive_l{length * 100:.0f}cm_seed{job['seed']}.json").write_text(
            json.dumps({**primitive, "job": job}, indent=1) + "\n")
        print(f"  from {start}: {progress['rollouts']} rollouts (+{progress['check_rollouts']} "
              f"stop-test), reward {primitive['reward']:.3f}; stored primitive "
              f"{primitive['id']} -> model v{job['version']}")
    return ran


def summary(client: ServiceClient) -> None:
    """The database's primitives, every version's orders, a prediction for an unseen length."""
    print("\nprimitives:")
    for p in client.primitives(SKILL):
        print(f"  {p['id']:>3}  l = {p['task']['length']:.2f} m  reward {p['reward']:.3f}  "
              f"{p['rollouts']} rollouts  job {p['job_id']}")
    print("model versions:")
    for v in client.model_history(SKILL):
        print(f"  v{v['version']}: {v['cause']} of primitive {v['primitive_id']}, "
              f"K = {v['n_primitives']}, orders {v['orders']}")
    model = client.model(SKILL)
    print(f"criterion {model['criterion']} of v{model['version']}, per order:")
    for dim, column in model["table"][model["criterion"]].items():
        print(f"  {dim}: " + ", ".join(f"{o}: {v:.2f}" for o, v in column.items()
                                       if v is not None))
    pred = client.predict(SKILL, {"length": UNSEEN})
    print(f"prediction for unseen l = {UNSEEN} m from v{pred['version']}: extrapolation "
          f"{pred['extrapolation']}, y[:3] = {[round(v, 1) for v in pred['weights']['y'][:3]]}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gpdmp.worker.main_job",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--data-dir", type=Path, default=Path("data"),
                        help="directory of the SQLite database (default ./data)")
    parser.add_argument("--out", type=Path, default=Path("out/main-job"),
                        help="where primitive JSONs and figures go (default ./out/main-job)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-rollouts", type=int, default=MAX_ROLLOUTS)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)

    # Lazy: --help and argument errors need neither numpy nor the plugin's simulator.
    from gpdmp.worker.environment import plugin_for
    from gpdmp.worker.learn import check_seed

    try:
        check_seed(args.seed)
    except ValueError as exc:
        parser.error(f"--seed: {exc}")
    try:
        plugin = plugin_for(SKILL)
    except ValueError as exc:
        parser.error(str(exc))
    if not 1 <= args.max_rollouts <= MAX_JOB_ROLLOUTS:
        parser.error(f"--max-rollouts must be in [1, {MAX_JOB_ROLLOUTS}], got {args.max_rollouts}")
    data_dir = args.data_dir.resolve()
    data_dir.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        with local_service(data_dir) as url, ServiceClient(url) as client:
            print(f"service on {url}, database {data_dir / 'gpdmp.sqlite3'} "
                  f"(log: {data_dir / 'service.log'})")
            if client.dmp_config(SKILL) != plugin.demonstration().config:
                # Weights only mean something with the DMP config they were learned with.
                raise RuntimeError(f"the service's {SKILL} DMP config differs from the "
                                   "imitated demonstration's")
            log = data_dir / "worker.log"
            with local_worker(url, log, name="main-job-worker", plot_dir=args.out.resolve()):
                print(f"worker process started (log: {log})")
                ran = run_sequence(client, args.out, seed=args.seed,
                                   max_rollouts=args.max_rollouts, quiet=args.quiet)
            summary(client)
            print(f"\nfigures and primitive JSONs in {args.out}/; try "
                  f"`gpdmp-service serve` and http://127.0.0.1:8000/docs")
    except (ServiceError, RuntimeError, httpx.HTTPError) as exc:
        print(f"main job: {exc}", file=sys.stderr)
        return 1
    return 0 if all(job["status"] == "done" for job in ran) else 3


if __name__ == "__main__":
    raise SystemExit(main())
