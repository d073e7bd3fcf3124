"""Machine and version header shared by every benchmark results file."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata as _md
import os
import platform
import subprocess

_PACKAGES = (
    "numpy", "scipy", "scikit-learn", "mujoco", "fastapi", "uvicorn", "sqlalchemy",
    "movement-primitives",
)


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _git_rev() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine_header(title: str) -> str:
    """Markdown header: date, commit, CPU, cores, memory, Python and package versions."""
    versions = []
    for name in _PACKAGES:
        try:
            versions.append(f"{name} {_md.version(name)}")
        except _md.PackageNotFoundError:
            pass
    mem_gib = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return "\n".join([
        f"# {title}",
        "",
        f"- date: {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}, commit {_git_rev()}",
        f"- machine: {_cpu_model()}, {os.cpu_count()} cores, {mem_gib:.0f} GiB, "
        f"{platform.system()} {platform.release()}",
        f"- Python {platform.python_version()}; " + ", ".join(versions),
        "",
    ])


def write_results(filename: str, title: str, body: str) -> str:
    """Write benchmarks/results/<filename> with the machine header; return the path."""
    path = os.path.join(os.path.dirname(__file__), "results", filename)
    with open(path, "w") as fh:
        fh.write(machine_header(title) + "\n" + body.rstrip() + "\n")
    return path
