"""The preregistered protocol (``protocol.json`` beside this module): what the calibration and
the reproduction run and how every verdict follows from the numbers (issue 16).

The file was committed on its own before any run it governs; the calibration, the experiment
and the report read their seeds, streams, thresholds and rules from it, and ``report.json``
records its path, sha256 and the commit that added it, so a reader can check that the rules
came first (``git log --format=%H -- <path>``).
"""

from __future__ import annotations

import functools
import hashlib
import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

PATH = Path(__file__).with_name("protocol.json")
WORDS = ("reproduced", "partly", "not reproduced", "not testable here")


@functools.cache
def load() -> dict[str, Any]:
    """The protocol as a dict (read once)."""
    return json.loads(PATH.read_text())


def record() -> dict[str, Any]:
    """Where the protocol is, its sha256 and the commit that added it (None outside git)."""
    data = PATH.read_bytes()
    commit = None
    try:
        out = subprocess.run(["git", "log", "--diff-filter=A", "--format=%H", "--", PATH.name],
                             capture_output=True, text=True, cwd=PATH.parent, check=True)
        commit = out.stdout.split()[-1] if out.stdout.split() else None
    except (OSError, subprocess.CalledProcessError):
        pass
    return {"path": "gpdmp/environments/ball_in_cup/experiments/protocol.json",
            "name": load()["name"], "sha256": hashlib.sha256(data).hexdigest(),
            "commit": commit}


def claim(claim_id: str) -> dict[str, Any]:
    """The protocol's entry for one claim; KeyError for a claim it does not register."""
    for c in load()["claims"]:
        if c["id"] == claim_id:
            return c
    raise KeyError(f"claim {claim_id!r} is not in the protocol")


def count_verdict(k: int, n: int) -> str:
    """Rule ``count``: holds in >= 75 % of n seeds reproduced, >= 25 % partly."""
    if n == 0:
        return "not reproduced"
    return "reproduced" if k >= 0.75 * n else "partly" if k >= 0.25 * n else "not reproduced"


def sign_test(wins: int, losses: int) -> float:
    """Two-sided exact binomial p of ``wins`` vs ``losses`` (ties dropped); 1.0 if none."""
    from scipy.stats import binomtest

    return 1.0 if wins + losses == 0 else float(binomtest(wins, wins + losses, 0.5).pvalue)


def paired_verdict(better: list[bool | None]) -> tuple[str, dict[str, Any]]:
    """Rule ``paired`` over pairs: True = A better, False = A worse, None = tied."""
    wins = sum(b is True for b in better)
    losses = sum(b is False for b in better)
    n = len(better)
    p = sign_test(wins, losses)
    alpha = load()["statistics"]["alpha"]
    verdict = ("reproduced" if n and wins >= 0.75 * n and p < alpha
               else "partly" if wins > losses else "not reproduced")
    return verdict, {"wins": wins, "losses": losses, "ties": n - wins - losses, "n": n,
                     "sign_test_p": p}


def compare(a: float, b: float, lower_is_better: bool = False) -> bool | None:
    """True if a is better than b, False if worse, None if tied."""
    if a == b:
        return None
    return (a < b) if lower_is_better else (a > b)


def ratio_of_medians(model: list[float], nearest: list[float]) -> dict[str, Any]:
    """Rule ``ratio``: median(nearest) / median(model) over paired seeds, its bootstrap 95 %
    interval, the sign test and the verdict."""
    m, nn = np.asarray(model, float), np.asarray(nearest, float)
    ratio = float(np.median(nn) / max(1.0, np.median(m)))
    rng = np.random.default_rng(20261217)
    idx = rng.integers(0, len(m), size=(10000, len(m)))
    boot = np.median(nn[idx], axis=1) / np.maximum(1.0, np.median(m[idx], axis=1))
    lo, hi = (float(x) for x in np.percentile(boot, [2.5, 97.5]))
    wins, losses = int(np.sum(m < nn)), int(np.sum(m > nn))
    p = sign_test(wins, losses)
    alpha = load()["statistics"]["alpha"]
    faster = lo > 1 and p < alpha
    verdict = "reproduced" if ratio >= 3 and faster else "partly" if faster else "not reproduced"
    return {"ratio": ratio, "ci95": [lo, hi], "wins": wins, "losses": losses,
            "ties": len(m) - wins - losses, "sign_test_p": p, "n": len(m), "verdict": verdict}
