"""A local service for the main job, the experiments, the benchmarks and the tests:
``python -m gpdmp.service serve`` in a subprocess on a free loopback port, ready once ``/health``
answers, stopped with SIGTERM (SIGKILL after a grace period); and worker processes for it
(``start_worker``).

Only the standard library and httpx: the worker image, which has no FastAPI or SQLAlchemy,
imports this module too; the service runs in its own interpreter.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

import httpx

HEALTH_PATH = "/health"
LOOPBACK = "127.0.0.1"
# What a shell may hold for a deployment: a local service gets only what its caller passes.
NOT_INHERITED = ("GPDMP_DATABASE_URL", "GPDMP_API_TOKEN")
OUTPUT_TAIL = 3000  # characters of the server's output quoted in an error


# What a local service and a simulated experiment import; the extra that installs them.
EXPERIMENT_MODULES = ("mujoco", "matplotlib", "uvicorn", "fastapi", "sqlalchemy", "httpx")
EXPERIMENT_EXTRA = "gpdmp[experiments]"


def refuse_without_extra(command: str) -> bool:
    """Print ``missing_extra``'s line on stderr and return True if ``command`` cannot run."""
    missing = missing_extra(command)
    if missing is not None:
        print(f"gpdmp-worker: error: {missing}", file=sys.stderr)
    return missing is not None


def missing_extra(command: str, modules: Sequence[str] = EXPERIMENT_MODULES) -> str | None:
    """One line naming the extra to install when a module ``command`` needs is missing (the
    deployable worker image has no web framework, so an experiment would fail minutes in,
    inside a child process); None when all are there."""
    import importlib.util

    for module in modules:
        if importlib.util.find_spec(module) is None:
            return (f"`{command}` runs the simulator and a local service, and {module} is not "
                    f"installed: pip install '{EXPERIMENT_EXTRA}'")
    return None


def _child_env(extra: Mapping[str, str] | None) -> dict[str, str]:
    """This process's environment less ``NOT_INHERITED``, plus ``extra``."""
    return {**{k: v for k, v in os.environ.items() if k not in NOT_INHERITED}, **(extra or {})}


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port nothing listens on at the moment (the OS's pick)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def wait_healthy(url: str, timeout: float = 60.0, *,
                 gone: Callable[[], str | None] = lambda: None,
                 output: Callable[[], str] = lambda: "") -> None:
    """Poll ``url`` + /health until it answers 200.

    RuntimeError when ``gone()`` returns a reason (the server ended, e.g. its exit code) or
    when ``timeout`` s have passed (with the last answer or connection error); either message
    ends with ``output()``, the server's last output, when there is any.
    """
    deadline = time.monotonic() + timeout
    last = "no answer"

    def failed(message: str) -> RuntimeError:
        tail = output()
        return RuntimeError(f"{message}; its output ends:\n{tail}" if tail else message)

    with httpx.Client(timeout=2.0) as http:
        while True:
            reason = gone()
            if reason is not None:
                raise failed(f"the service at {url} ended before it answered ({reason})")
            try:
                response = http.get(url + HEALTH_PATH)
                if response.status_code == 200:
                    return
                last = f"HTTP {response.status_code}: {response.text[:200]}"
            except httpx.HTTPError as exc:
                last = f"{type(exc).__name__}: {exc}"
            if time.monotonic() > deadline:
                raise failed(f"the service at {url} did not answer {HEALTH_PATH} with 200 "
                             f"within {timeout:g} s (last: {last})")
            time.sleep(0.1)


def stop_process(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """SIGTERM, then SIGKILL if it has not exited after ``grace`` s; waits for it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class LocalService:
    """``python -m gpdmp.service serve`` on a free loopback port (``port``, ``url``).

    ``program`` is the command line up to ``serve`` (another interpreter, or an installed
    ``gpdmp-service``). ``env`` is added to this process's environment, less ``NOT_INHERITED``;
    ``args`` go to ``serve``. Its stdout and stderr are appended to ``log_path`` (default: a
    temporary file that ``close`` removes); ``output()`` is their tail. ``start`` may follow
    ``stop`` (a restart on the same port). As a context manager: started on entry, closed on exit.
    """

    def __init__(self, env: Mapping[str, str] | None = None, *, args: Sequence[str] = (),
                 log_path: Path | None = None, cwd: Path | None = None,
                 log_level: str = "warning", port: int | None = None,
                 program: Sequence[str] = (sys.executable, "-m", "gpdmp.service")) -> None:
        self.port = port or free_port()
        self.url = f"http://{LOOPBACK}:{self.port}"
        self.env = _child_env(env)
        self.command = [*program, "serve", "--host", LOOPBACK,
                        "--port", str(self.port), "--log-level", log_level, *args]
        self.cwd = cwd
        self._temporary_log = log_path is None
        if log_path is None:
            fd, name = tempfile.mkstemp(prefix=f"gpdmp-service-{self.port}-", suffix=".log")
            os.close(fd)
            log_path = Path(name)
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 60.0) -> LocalService:
        """Start the server and wait for /health (RuntimeError, the server stopped, if it
        exits first or does not answer in ``timeout`` s)."""
        if self.running:
            raise RuntimeError(f"the service at {self.url} is running already")
        with open(self.log_path, "ab") as log:  # the child keeps its own descriptor
            self.proc = subprocess.Popen(self.command, env=self.env, cwd=self.cwd, stdout=log,
                                         stderr=subprocess.STDOUT)
        try:
            wait_healthy(self.url, timeout, gone=self._exit_code, output=self.output)
        except BaseException:
            self.stop()
            raise
        return self

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def _exit_code(self) -> str | None:
        code = None if self.proc is None else self.proc.poll()
        return None if code is None else f"exit code {code}"

    def output(self, chars: int = OUTPUT_TAIL) -> str:
        """The last ``chars`` characters the server wrote (stdout and stderr)."""
        try:
            return self.log_path.read_text(errors="replace")[-chars:]
        except OSError:
            return ""

    def stop(self, grace: float = 10.0) -> None:
        """SIGTERM (SIGKILL after ``grace`` s); the port stays this object's for ``start``."""
        if self.proc is not None:
            stop_process(self.proc, grace)
        self.proc = None

    def close(self) -> None:
        self.stop()
        if self._temporary_log:
            self.log_path.unlink(missing_ok=True)

    def __enter__(self) -> LocalService:
        if not self.running:
            try:
                self.start()
            except BaseException:
                self.close()
                raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextlib.contextmanager
def local_service(data_dir: Path, startup_timeout: float = 60.0) -> Iterator[str]:
    """A service on the embedded SQLite default in ``data_dir`` (created; the service migrates
    it itself), logging to ``data_dir``/service.log; yields its base URL."""
    data_dir.mkdir(parents=True, exist_ok=True)
    service = LocalService({"GPDMP_DATA_DIR": str(data_dir)},
                           log_path=data_dir / "service.log")
    with service.start(startup_timeout):
        yield service.url


def start_worker(url: str, name: str, log_path: Path, *args: str,
                 env: Mapping[str, str] | None = None,
                 program: Sequence[str] = (sys.executable, "-m", "gpdmp.worker")
                 ) -> subprocess.Popen:
    """``python -m gpdmp.worker run --service URL --name NAME ARGS`` in a subprocess, its
    stdout and stderr appended to ``log_path``. ``env`` is added to this process's environment,
    less ``NOT_INHERITED``; ``program`` is the command line up to ``run`` (e.g. a wrapper
    module). Stop it with ``stop_process`` (SIGTERM: it hands a running job back)."""
    with open(log_path, "ab") as log:  # the child keeps its own descriptor
        return subprocess.Popen([*program, "run", "--service", url, "--name", name, *args],
                                env=_child_env(env), stdout=log, stderr=subprocess.STDOUT)
