"""The main job on the embedded default: a local service on SQLite and a local worker.

``python -m worker.demo`` (what ``make demo`` runs):

1. starts ``gpdmp-service serve`` on a free loopback port over the default SQLite file
   (``data/gpdmp.sqlite3``; the service migrates it itself);
2. learns the first primitive at l = 0.37 m from the demonstration with PoWER in MuJoCo and
   stores it (``POST /primitives``);
3. for 0.34 m and then 0.33 m (the paper's incremental sequence) asks the service for a starting
   policy (``GET /predict``), refines it with PoWER there and stores the result, so the model
   is refitted and its orders reselected after each insert;
4. prints the selected orders and the model's prediction for an unseen length (0.40 m),
   writes each learned primitive's JSON and figures under ``out/demo/``, stops the service.

Running the job again resumes: lengths the database already holds are not learned again, and
each insert carries an Idempotency-Key (skill, length, seed), so a retried request stores
nothing twice.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

from worker.client import ServiceClient, ServiceError

SKILL = "ball-in-cup"
SEQUENCE = (0.37, 0.34, 0.33)
UNSEEN = 0.40


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def local_service(data_dir: Path, startup_timeout: float = 60.0) -> Iterator[str]:
    """Run ``python -m service serve`` on SQLite in ``data_dir``; yield its base URL."""
    port = _free_port()
    env = {**os.environ, "GPDMP_DATA_DIR": str(data_dir)}
    env.pop("GPDMP_DATABASE_URL", None)           # the embedded default, whatever the shell has
    env.pop("GPDMP_API_TOKEN", None)
    proc = subprocess.Popen([sys.executable, "-m", "service", "serve", "--host", "127.0.0.1",
                             "--port", str(port), "--log-level", "warning"], env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + startup_timeout
        with ServiceClient(url, timeout=2.0) as probe:
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(f"the service exited with code {proc.returncode}")
                try:
                    probe.health()
                    break
                except (httpx.HTTPError, ServiceError) as exc:
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"the service did not start in {startup_timeout} s: "
                                           f"{exc}") from None
                    time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m worker.demo", description=__doc__.split(
        "\n")[0])
    parser.add_argument("--data-dir", type=Path, default=Path("data"),
                        help="directory of the SQLite database (default ./data)")
    parser.add_argument("--out", type=Path, default=Path("out/demo"),
                        help="where primitive JSONs and figures go (default ./out/demo)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-rollouts", type=int, default=400)
    args = parser.parse_args(argv)

    from gpdmp.dmp import DMP
    from worker import plots
    from worker.cli import learn_with_progress
    from worker.learn import imitate_demonstration
    from worker.task import BallInCupTask, check_seed

    try:
        check_seed(args.seed)
    except ValueError as exc:
        parser.error(f"--seed: {exc}")
    if args.max_rollouts < 1:
        parser.error(f"--max-rollouts must be >= 1, got {args.max_rollouts}")
    args.data_dir.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    task = BallInCupTask()
    try:
        with local_service(args.data_dir.resolve()) as url, ServiceClient(url) as client:
            print(f"service on {url}, database {args.data_dir.resolve() / 'gpdmp.sqlite3'}")
            skill_config = client.dmp_config(SKILL)
            demonstration = imitate_demonstration()
            if skill_config != demonstration.config:
                # Weights only mean something with the DMP config they were learned with.
                raise RuntimeError(f"the service's {SKILL} DMP config differs from the "
                                   f"imitated demonstration's: {skill_config}")
            for i, length in enumerate(SEQUENCE):
                task_param = {"length": length}
                known = client.primitives_at(SKILL, task_param)
                if known:
                    # The database already holds this length (an earlier run): the job resumes
                    # after it instead of learning it again from a different model version.
                    print(f"\nl = {length} m: already stored as primitive {known[0]['id']}")
                    continue
                if i == 0:
                    start, origin = demonstration, "the imitated demonstration"
                else:
                    start, pred = client.predicted_dmp(SKILL, task_param, config=skill_config)
                    origin = (f"the global model v{pred['model_version']} (orders "
                              f"{pred['orders']}, extrapolation {pred['extrapolation']})")
                print(f"\nl = {length} m: PoWER from {origin}")
                learned = learn_with_progress(task, start, length, seed=args.seed,
                                              max_rollouts=args.max_rollouts)
                (args.out / f"primitive_{learned.tag}.json").write_text(
                    json.dumps(learned.to_dict(), indent=1) + "\n")
                plots.primitive_figures(task, start, learned, args.out)
                if not learned.converged:
                    print(f"  not converged within {args.max_rollouts} rollouts: not stored")
                    continue
                stored = client.post_primitive(
                    SKILL, task_param, DMP(learned.config, learned.weights),
                    source="learned", reward=learned.reward, rollouts=learned.rollouts,
                    idempotency_key=f"demo:{SKILL}:{length}:{args.seed}")
                version = stored["model_version"]
                print(f"  {learned.rollouts} rollouts, reward {learned.reward:.3f}, valid "
                      f"{learned.valid}; stored primitive {stored['primitive']['id']} -> model "
                      f"v{version['version']} on {version['n_primitives']} primitives, orders "
                      f"{version['orders']}")
            model = client.model(SKILL)
            pred = client.predict(SKILL, {"length": UNSEEN})
            print(f"\nmodel v{model['version']} ({model['criterion']}) on primitives "
                  f"{model['primitive_ids']}: orders {model['orders']}")
            for dim, column in model["table"][model["criterion"]].items():
                print(f"  {dim}: " + ", ".join(f"order {o}: {v:.2f}" for o, v in column.items()
                                               if v is not None))
            print(f"prediction for unseen l = {UNSEEN} m: extrapolation "
                  f"{pred['extrapolation']}, y[:3] = "
                  f"{[round(v, 1) for v in pred['weights']['y'][:3]]}")
            print(f"\nfigures and primitive JSONs in {args.out}/; try "
                  f"`gpdmp-service serve` and {url.rsplit(':', 1)[0]}:8000/docs")
    except (ServiceError, RuntimeError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    finally:
        task.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
