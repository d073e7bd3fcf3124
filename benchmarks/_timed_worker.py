"""``gpdmp-worker`` with every service request timed, for the jobs benchmark.

``python -m benchmarks._timed_worker TIMINGS.jsonl run --service URL ...`` runs the real
``gpdmp.worker.cli.main`` on the remaining arguments; the only change is a wrapper around
``ServiceClient._request`` that appends one JSON line per request (method, path, status, wall
start, duration in ms, thread, and for a successful claim the job id) to TIMINGS.jsonl. Times
are the worker's round trips over loopback: the service's cost as the worker pays it.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time


def _install(out_path: str) -> None:
    from gpdmp.worker.client import ServiceClient

    original = ServiceClient._request
    out = open(out_path, "a", buffering=1)  # line-buffered, open as long as the process
    lock = threading.Lock()

    def timed(self, method: str, path: str, **kwargs):
        started, t0 = time.time(), time.perf_counter()
        response = original(self, method, path, **kwargs)
        ms = (time.perf_counter() - t0) * 1e3
        job = (response.json()["job"]["id"]
               if path == "/jobs/claim" and response.status_code == 200 else None)
        record = {"pid": os.getpid(), "method": method, "path": path,
                  "status": response.status_code, "start": started, "ms": ms,
                  "thread": threading.current_thread().name, "job": job}
        with lock:
            out.write(json.dumps(record) + "\n")
        return response

    ServiceClient._request = timed  # type: ignore[method-assign]  # wrapped on purpose: timing


if __name__ == "__main__":
    _install(sys.argv[1])
    from gpdmp.worker.cli import main

    raise SystemExit(main(sys.argv[2:]))
