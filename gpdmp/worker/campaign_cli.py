"""``gpdmp-worker campaign start | status | cancel``: campaigns from the command line.

``campaign start --range length=0.30:0.45`` asks the service to cover that task range (a vector
parameter: ``NAME=LO:HI,LO:HI,...``; ``--range`` once per parameter); the service chooses,
queues and validates the steps, which workers (``gpdmp-worker run``) carry out. ``--wait``
follows it with a progress bar over the budget (the rollouts spent, and by kind: exploration,
stop tests, validation) and the coverage as it grows; it ends with the coverage and exit 0 when
done, 3 when it ended without covering the range (exhausted, cancelled, failed). Exit 1: the
service refused or could not be reached; 2: bad input (the service's 422 included).
"""

from __future__ import annotations

import argparse
import sys
import time
import uuid
from typing import Any

from gpdmp.constants import CAMPAIGN_STATUSES, MAX_ROLLOUTS, N_VALIDITY, PLANS
from gpdmp.version import add_version
from gpdmp.worker.jobs_cli import service_client, service_options
from gpdmp.worker.tasks import parse_number, parse_task

EXIT_NOT_COVERED = 3
ENDED = frozenset(CAMPAIGN_STATUSES) - {"running"}


def add_parser(sub) -> None:
    """Register ``campaign`` (with start, status, cancel) on the gpdmp-worker subparsers."""
    campaign = sub.add_parser(
        "campaign", help="cover a task range: the service chooses what to learn next",
        description=__doc__.split("\n\n")[1])
    add_version(campaign)
    commands = campaign.add_subparsers(dest="campaign_command", required=True)
    start = commands.add_parser("start", help="start a campaign (and follow it with --wait)")
    service_options(start)
    start.add_argument("--range", action="append", default=[], required=True,
                       metavar="NAME=LO:HI", help="the range of one task parameter to cover "
                       "(repeatable; a vector parameter: LO:HI,LO:HI,...)")
    start.add_argument("--plan", choices=PLANS, default="active",
                       help="how the next task is chosen (default %(default)s)")
    start.add_argument("--task", action="append", default=[], metavar="NAME=VALUE",
                       help="the fixed plan's tasks in order, one parameter per option (a "
                            "skill with one parameter: --task length=0.37 --task length=0.34)")
    start.add_argument("--skill", help="skill (default: the service's default skill)")
    start.add_argument("--budget", type=int, default=None,
                       help="rollouts of every kind it may spend (default: the service's)")
    start.add_argument("--seed", type=int, default=0,
                       help="seed of its plan's choices and its jobs (default %(default)s)")
    start.add_argument("--workers", type=int, default=1, help="its jobs at once (default 1)")
    start.add_argument("--max-rollouts", type=int, default=MAX_ROLLOUTS,
                       help="exploration cap of each learn job (default %(default)s)")
    start.add_argument("--trials", type=int, default=N_VALIDITY,
                       help="held-out rollouts per validated task (default %(default)s)")
    start.add_argument("--wait", action="store_true", help="follow it until it ends")
    status = commands.add_parser("status", help="the campaigns at a glance, or one in full")
    service_options(status)
    status.add_argument("campaign", nargs="?", type=int, help="a campaign id")
    cancel = commands.add_parser("cancel", help="cancel a campaign and its jobs")
    service_options(cancel)
    cancel.add_argument("campaign", type=int, help="the campaign's id")
    for parser in (start, status, cancel):
        add_version(parser)


def parse_range(items: list[str]) -> dict[str, Any]:
    """``NAME=LO:HI`` (or ``NAME=LO:HI,LO:HI`` for a vector parameter) options -> the body's
    range; ValueError if malformed."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not name or not sep or not value:
            raise ValueError(f"--range expects NAME=LO:HI, got {item!r}")
        if name in out:
            raise ValueError(f"--range: task parameter '{name}' given twice")
        pairs = []
        for part in value.split(","):
            ends = part.split(":")
            if len(ends) != 2:
                raise ValueError(f"--range {name}: expected LO:HI, got {part!r}")
            pairs.append([parse_number(e, f"--range {name}") for e in ends])
        out[name] = pairs[0] if len(pairs) == 1 else pairs
    return out


def body_of(args: argparse.Namespace) -> dict[str, Any]:
    """The POST /campaigns body of ``campaign start``'s options; ValueError for bad input."""
    body: dict[str, Any] = {"range": parse_range(args.range), "plan": args.plan,
                            "seed": args.seed, "workers": args.workers,
                            "max_rollouts": args.max_rollouts, "trials": args.trials}
    if args.task:
        if args.plan != "fixed":
            raise ValueError("--task applies to --plan fixed only")
        body["tasks"] = [parse_task([item]) for item in args.task]
    elif args.plan == "fixed":
        raise ValueError("--plan fixed needs its tasks: --task NAME=VALUE (repeatable)")
    if args.skill:
        body["skill"] = args.skill
    if args.budget is not None:
        body["budget"] = args.budget
    return body


def coverage_text(coverage: dict[str, Any] | None) -> str:
    if not coverage:
        return "none"
    return ", ".join(f"{k} {v}" for k, v in coverage.items())


def rollouts_text(r: dict[str, int]) -> str:
    return (f"{r['total']} rollouts ({r['exploration']} exploration, {r['stop_test']} "
            f"stop-test, {r['validation']} validation)")


def run(args: argparse.Namespace) -> int:
    """One of the campaign commands (errors: gpdmp.worker.jobs_cli.run's handling)."""
    command = {"start": _start, "status": _status, "cancel": _cancel}
    return command[args.campaign_command](args)


def _start(args) -> int:
    body = body_of(args)
    with service_client(args, retry_for=5.0) as client:
        # A key: the client's retry of a request whose answer was lost starts nothing twice.
        campaign = client.start_campaign(body, idempotency_key=f"cli-{uuid.uuid4().hex}")
        print(f"campaign {campaign['id']} running: {campaign['plan']} over "
              f"{campaign['range']}, budget {campaign['budget']} rollouts")
        if not args.wait:
            return 0
        campaign = follow(client, campaign["id"])
    return report(campaign)


def follow(client, campaign_id: int, poll: float = 1.0, quiet: bool = False) -> dict:
    """Follow a campaign until it ends (a bar over its budget); its last state."""
    from tqdm import tqdm

    campaign = client.campaign(campaign_id)
    bar = tqdm(total=campaign["budget"], unit="rollout", file=sys.stderr, disable=quiet,
               desc=f"campaign {campaign_id}")
    try:
        while True:
            spent = campaign["rollouts"]
            bar.n = min(spent["total"], campaign["budget"])
            bar.set_postfix(status=campaign["status"], steps=len(campaign["steps"] or ()),
                            explore=spent["exploration"], stop=spent["stop_test"],
                            validate=spent["validation"],
                            coverage=coverage_text(campaign["coverage"]), refresh=False)
            bar.refresh()
            if campaign["status"] in ENDED:
                return campaign
            time.sleep(poll)
            campaign = client.campaign(campaign_id)
    finally:
        bar.close()


def report(campaign: dict) -> int:
    """How a followed campaign ended; the exit code of ``start --wait``."""
    print(f"campaign {campaign['id']} {campaign['status']}: coverage "
          f"{coverage_text(campaign['coverage'])} (model v{campaign['coverage_version']}) "
          f"after {len(campaign['steps'] or ())} steps, {rollouts_text(campaign['rollouts'])}"
          + (f"; {campaign['error']}" if campaign["error"] else ""))
    return 0 if campaign["status"] == "done" else EXIT_NOT_COVERED


def _status(args) -> int:
    with service_client(args) as client:
        if args.campaign is not None:
            c = client.campaign(args.campaign)
            print(f"campaign {c['id']} {c['status']}: {c['plan']} over {c['range']} "
                  f"({c['skill']}), budget {c['budget']}, {c['workers']} worker(s)")
            print(f"  coverage {coverage_text(c['coverage'])} (model v{c['coverage_version']})"
                  f", {rollouts_text(c['rollouts'])}" + (f"; {c['error']}" if c["error"] else ""))
            for s in c["steps"]:
                what = s["task"] if s["kind"] == "learn" else f"model v{s['version'] or '?'}"
                score = "" if s["score"] is None else f" score {s['score']:.3g}"
                print(f"  {s['position']:>3} {s['kind']:<8} {str(what):<18} job {s['job_id']} "
                      f"{s['job_status']:<9} {s['rollouts']['total']:>5} rollouts{score}: "
                      f"{s['reason']}")
            return 0
        items = client.campaigns()
        print(f"{'id':>5} {'status':<10} {'plan':<7} {'range':<24} {'rollouts':>8}  coverage")
        for c in items:
            print(f"{c['id']:>5} {c['status']:<10} {c['plan']:<7} {str(c['range']):<24} "
                  f"{c['rollouts']['total']:>8}  {coverage_text(c['coverage'])}")
        if not items:
            print("no campaigns")
        return 0


def _cancel(args) -> int:
    with service_client(args) as client:
        c = client.cancel_campaign(args.campaign)
        print(f"campaign {c['id']} {c['status']}, {rollouts_text(c['rollouts'])}")
        return 0
