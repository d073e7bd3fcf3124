"""The paper's Section IV through the real system (issue 9, part 2): one function per claim.

Per seed (PoWER seed = exploration stream; stop-test stream ``STREAMS.stop_test(seed)``;
verdicts on held-out streams only, ``gpdmp.environments.ball_in_cup.experiments.common``), a local
service on a temporary SQLite file stores the primitives, refits and serves the predictions, as
the main job does; the learner runs in-process. Three skills share the bundled ball-in-cup
definition and differ only in their database or selection setting:

- ``ball-in-cup`` (default selection: modified BIC, s from the linear fit): the incremental
  database. 0.37 from the demonstration, then 0.34 and 0.33 each from the model's prediction
  (IV-B), then 0.40 learned from the model's prediction (IV-C) is added (IV-D).
- ``ball-in-cup-replicates``: the same primitives, modified BIC with s fixed beforehand from
  replicate primitives (the 0.37 m primitives of all seeds, ``replicate_noise_scale``).
- ``ball-in-cup-nonincremental``: 0.37, then 0.34, 0.33 and 0.40 each learned from the
  nearest stored primitive (IV-D's non-incremental database).

Experiments: ``incremental`` (IV-B, Fig. 3), ``speedup`` (IV-C, Fig. 4), ``selection``
(IV-D, Figs. 5-6, and the criteria), ``extrapolation`` (Fig. 7). Seeds run in parallel
processes (``workers``), one rollout thread each: PoWER runs one rollout per iteration.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gpdmp import assets
from gpdmp.constants import DEFAULT_SKILL
from gpdmp.dmp import parse_weights
from gpdmp.environments.ball_in_cup.experiments.common import (
    grid,
    imitation_at,
    learned_summary,
    n_valid,
    sweep,
    valid_range,
)

SKILL = DEFAULT_SKILL
REPLICATES = f"{SKILL}-replicates"
NONINCREMENTAL = f"{SKILL}-nonincremental"
SKILL_FILE = assets.path("skills", f"{SKILL}.json")
BASE, SEQUENCE, ADDED = 0.37, (0.34, 0.33), 0.40
EXTRAPOLATE = 0.45
# Limits a Fig. 7 trajectory is judged against. The paper gives none for its KUKA LBR 4+;
# these are the bounds the demonstration generator keeps a human-like swing within
# (assets/demonstration.json): an assumption of ours, stated in the report.
SPEED_LIMIT = 2.0    # m/s
ACCEL_LIMIT = 30.0   # m/s^2


def _spec() -> dict:
    from gpdmp.environments.ball_in_cup.experiments import protocol

    return protocol.load()["experiment"]


@dataclasses.dataclass(frozen=True)
class Settings:
    """One run of ``gpdmp-worker experiment paper``; the full run's values are the
    preregistered protocol's (``protocol.json``, section ``experiment``).

    ``seeds`` run every experiment; ``headline_seeds`` beyond them run only the headline's
    learning (0.37, 0.34, 0.33, then 0.40 m from the model and from the nearest primitive).
    """

    seeds: tuple[int, ...]
    headline_seeds: tuple[int, ...]
    lengths: tuple[float, ...]
    streams: int
    draws: int
    targets: tuple[float, ...]
    cap: int
    level: str | None = None
    workers: int = 2
    quick: bool = False

    @classmethod
    def make(cls, *, quick: bool = False, seeds: Sequence[int] | None = None,
             headline_seeds: Sequence[int] | None = None, level: str | None = None,
             workers: int = 2) -> Settings:
        spec = _spec()
        if quick:
            base = cls(seeds=(0, 1), headline_seeds=(0, 1, 2),
                       lengths=tuple(grid(0.31, 0.43, 0.03)), streams=2, draws=10,
                       targets=(0.40,), cap=150, quick=True)
        else:
            base = cls(seeds=tuple(spec["seeds"]), headline_seeds=tuple(spec["headline_seeds"]),
                       lengths=tuple(grid(*spec["lengths"])), streams=spec["streams"],
                       draws=spec["draws"], targets=tuple(spec["targets"]), cap=spec["cap"])
        if seeds is not None:
            base = dataclasses.replace(base, seeds=tuple(seeds))
        if headline_seeds is not None:
            base = dataclasses.replace(base, headline_seeds=tuple(headline_seeds))
        # The headline is judged on every seed that ran it: the full seeds and the extra ones.
        extra = tuple(s for s in base.headline_seeds if s not in base.seeds)
        return dataclasses.replace(base, headline_seeds=base.seeds + extra, level=level,
                                   workers=workers)


# ---- phase A: the 0.37 m primitive of every seed (also the replicates) ----------------------

def learn_base(seed: int, settings: Settings) -> dict:
    """0.37 m from the imitated demonstration; its weights and the run's summary."""
    from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
    from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
    from gpdmp.worker.learn import learn

    env = BallInCupEnvironment(level=settings.level, nthread=1)
    try:
        t0 = time.perf_counter()
        out = learn(env, imitate_demonstration(), {"length": BASE}, seed=seed,
                    max_rollouts=settings.cap,
                    progress=_progress(seed, BASE))
        return {"seed": seed, "weights": out.weights.tolist(),
                "run": learned_summary(out, time.perf_counter() - t0)}
    finally:
        env.close()


def _progress(seed: int, length: float, every: int = 100) -> Callable[[dict], None]:
    """A periodic progress line (rollouts and reward) for long learning runs."""
    def report(record: dict) -> None:
        if record["rollouts"] % every == 0:
            print(f"  seed {seed} l={length:.2f} m: {record['rollouts']} exploration + "
                  f"{record['check_rollouts']} stop-test rollouts, return "
                  f"{record['return']:.3f}, best {record['best']:.3f}", flush=True)
    return report


# ---- phase B: everything else, per seed -----------------------------------------------------

class _Run:
    """One seed's experiment state: environment, service client, sweep cache, rollout counter."""

    def __init__(self, seed: int, settings: Settings, env, client,
                 replicate_scale: list[float]) -> None:
        self.seed, self.settings, self.env, self.client = seed, settings, env, client
        self.replicate_scale = replicate_scale
        self.config = client.dmp_config(SKILL)
        self._sweeps: dict[str, dict] = {}
        self.sweep_rollouts = 0
        self.learned_040: dict = {}   # method -> Learned at 0.40 m (speedup -> selection)

    def learn(self, start, length: float):
        from gpdmp.worker.learn import learn

        t0 = time.perf_counter()
        out = learn(self.env, start, {"length": length}, seed=self.seed,
                    max_rollouts=self.settings.cap,
                    progress=_progress(self.seed, length))
        return out, learned_summary(out, time.perf_counter() - t0)

    def store(self, skill: str, length: float, weights: np.ndarray, reward: float,
              rollouts: int) -> dict:
        from gpdmp.dmp import DMP

        return self.client.post_primitive(skill, {"length": length}, DMP(self.config, weights),
                                          reward=reward, rollouts=rollouts)["model_version"]

    def store_learned(self, skill: str, out) -> dict:
        return self.store(skill, out.task["length"], out.weights, out.reward,
                          out.total_rollouts)

    def start(self, skill: str, length: float, method: str = "model"):
        dmp, _ = self.client.predicted_dmp(skill, {"length": length}, method=method,
                                           config=self.config)
        return dmp

    def database(self, skill: str) -> tuple[np.ndarray, np.ndarray]:
        """Stored task lengths [K] and weights [K, 2, N] of ``skill``."""
        items = self.client.primitives(skill)
        lengths = np.array([p["task"]["length"] for p in items])
        weights = np.array([parse_weights(self.config, p["weights"]) for p in items])
        return lengths, weights

    def judge(self, predict: Callable[[float], np.ndarray], db_lengths: np.ndarray) -> dict:
        """Held-out sweep of a model given as length -> weights [2, N] (cached by its
        predictions: two names for the same model are simulated once)."""
        preds = np.stack([predict(x) for x in self.settings.lengths])
        key = hashlib.sha1(np.round(preds, 9).tobytes()).hexdigest()
        if key not in self._sweeps:
            rates, valid, passes = [], [], []
            for x, w in zip(self.settings.lengths, preds, strict=True):
                one = sweep(self.env, self.config, w, [x], streams=self.settings.streams,
                            draws=self.settings.draws)
                self.sweep_rollouts += self.settings.streams * self.settings.draws
                rates += one["rates"]
                valid += one["valid"]
                passes += one["paper_test_passed_streams"]
            self._sweeps[key] = {"lengths": list(self.settings.lengths), "rates": rates,
                                 "valid": valid, "paper_test_passed_streams": passes}
        res = copy.deepcopy(self._sweeps[key])
        lo, hi = float(db_lengths.min()), float(db_lengths.max())
        inside = [v for x, v in zip(res["lengths"], res["valid"], strict=True)
                  if lo - 1e-9 <= x <= hi + 1e-9]
        res.update(range=valid_range(res), n_valid=n_valid(res),
                   interpolates=bool(inside) and all(inside))
        return res

    def models(self, skill: str) -> dict:
        """Selected orders, every criterion's choice and the held-out sweep of: the service's
        selected model, LWR, orders 0-4 (those with J <= K) and each criterion's orders."""
        from gpdmp.model import PolynomialModel
        from gpdmp.selection import SelectionSettings, select_orders

        lengths, weights = self.database(skill)
        k = len(lengths)
        info = self.client.model(skill)
        dims = list(self.config.dims)
        # Every criterion's choice as the service's refit made it (GET /model: "choices").
        chosen = {c: [by_dim[d] for d in dims] for c, by_dim in info["choices"].items()}
        # The replicate-s arm of the modified BIC on this database: settings no stored skill
        # has for the non-incremental database, so computed here (for the incremental one the
        # REPLICATES skill's service refit gives the same; reported in `replicate_arm`).
        rep = SelectionSettings(noise_scale="replicates",
                                replicate_scale=tuple(self.replicate_scale))
        chosen["modified_bic_replicates"] = list(select_orders(lengths, weights, rep).orders)

        def service(method: str) -> Callable[[float], np.ndarray]:
            return lambda x: self.start(skill, x, method).weights

        def poly(orders) -> Callable[[float], np.ndarray]:
            model = PolynomialModel(orders).fit(lengths, weights)
            return lambda x: model.predict([x])[0]

        # The table per criterion as a list over dimensions, as the report reads it.
        table = {c: [by_dim[d] for d in dims] for c, by_dim in info["table"].items()}
        out = {"K": k, "db_lengths": lengths.tolist(), "table": table,
               "orders": [info["orders"][d] for d in dims], "chosen": chosen,
               "noise_scale": [info["noise_scale"][d] for d in dims],
               "selection": info["selection"], "models": {}}
        out["models"]["selected"] = self.judge(service("model"), lengths)
        out["models"]["lwr"] = self.judge(service("lwr"), lengths)
        # Orders with J <= K (J = K interpolates); a higher order would be underdetermined.
        for p in range(min(4, k - 1) + 1):
            out["models"][f"order_{p}"] = self.judge(poly((p, p)), lengths)
        out["criteria"] = {c: {"orders": o, **_brief(self.judge(poly(tuple(o)), lengths))}
                           for c, o in chosen.items()}
        return out


def _brief(sweep_result: dict) -> dict:
    return {k: sweep_result[k] for k in ("range", "n_valid", "interpolates")}


def _skill_variants(replicate_scale: list[float]) -> list[dict]:
    """The replicate-arm and non-incremental skill definitions (bundled one, renamed)."""
    base = json.loads(SKILL_FILE.read_text())
    rep = copy.deepcopy(base)
    rep["name"] = REPLICATES
    rep["selection"] = {**base["selection"], "noise_scale": "replicates",
                        "replicate_scale": list(replicate_scale)}
    non = copy.deepcopy(base)
    non["name"] = NONINCREMENTAL
    return [rep, non]


def run_seed(seed: int, settings: Settings, base: dict, replicate_scale: list[float]) -> dict:
    """All four experiments for one seed; a plain dict."""
    from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
    from gpdmp.worker.client import ServiceClient
    from gpdmp.worker.local import local_service

    t0 = time.perf_counter()
    env = BallInCupEnvironment(level=settings.level, nthread=1)
    try:
        with tempfile.TemporaryDirectory(prefix="gpdmp-paper-") as tmp, \
                local_service(Path(tmp)) as url, ServiceClient(url) as client:
            for definition in _skill_variants(replicate_scale):
                client.create_skill(definition)
            run = _Run(seed, settings, env, client, replicate_scale)
            out: dict[str, Any] = {"seed": seed, "learning": {"0.37": base["run"]}}
            for skill in (SKILL, REPLICATES, NONINCREMENTAL):
                run.store(skill, BASE, np.asarray(base["weights"]), base["run"]["nominal_return"],
                          base["run"]["total_rollouts"])
            for name, fn in (("incremental", lambda: incremental(run, out["learning"])),
                             ("speedup", lambda: speedup(run)),
                             ("selection", lambda: selection(run, out)),
                             ("extrapolation", lambda: extrapolation(run))):
                out[name] = fn()
                print(f"seed {seed}: {name} done at {time.perf_counter() - t0:.0f} s "
                      f"({run.sweep_rollouts} held-out rollouts so far)", flush=True)
            out["sweep_rollouts"] = run.sweep_rollouts
            out["wall_s"] = round(time.perf_counter() - t0, 1)
            return out
    finally:
        env.close()


def incremental(run: _Run, learning: dict) -> dict:
    """IV-B / Fig. 3: 0.37 -> 0.34 -> 0.33 from the model's prediction; models after each."""
    stages = [{"inserted": BASE, "state": run.models(SKILL),
               "replicate_arm": _arm(run)}]
    for length in SEQUENCE:
        start = run.start(SKILL, length)
        out, summary = run.learn(start, length)
        learning[f"{length:.2f}"] = summary
        if not out.converged:
            # An unconverged primitive is not stored (as the main job does); the sequence
            # goes on with the database as it is.
            stages.append({"inserted": None, "skipped": length})
            continue
        for skill in (SKILL, REPLICATES):
            run.store_learned(skill, out)
        stages.append({"inserted": length, "state": run.models(SKILL),
                       "replicate_arm": _arm(run)})
    return {"stages": stages}


def _arm(run: _Run) -> dict:
    """The replicate-s arm's selection on its database (same primitives as the default)."""
    lengths, _ = run.database(REPLICATES)
    info = run.client.model(REPLICATES)
    dims = list(run.config.dims)
    sel = run.judge(lambda x: run.start(REPLICATES, x).weights, lengths)
    return {"orders": [info["orders"][d] for d in dims],
            "noise_scale": [info["noise_scale"][d] for d in dims], **_brief(sel)}


def speedup(run: _Run) -> dict:
    """IV-C / Fig. 4: rollouts to convergence at targets outside the database's range, from
    the model's prediction vs from the nearest stored primitive (same seed, same streams)."""
    lengths, _ = run.database(SKILL)
    res = {"db_lengths": lengths.tolist(), "targets": {}}
    for target in run.settings.targets:
        row = {}
        for method in ("model", "nearest"):
            start = run.start(SKILL, target, method)
            r0 = run.env.evaluate(run.config, start.weights[None], {"length": target})
            out, summary = run.learn(start, target)
            summary["start_nominal_return"] = float(r0.returns[0])
            row[method] = summary
            if abs(target - ADDED) < 1e-9:
                run.learned_040[method] = out
        res["targets"][f"{target:.2f}"] = row
    return res


def headline_seed(seed: int, settings: Settings, base: dict) -> dict:
    """A headline-only seed: 0.37 m (phase A), 0.34 and 0.33 m each from the model's
    prediction, then 0.40 m from the model's prediction and from the nearest primitive."""
    from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
    from gpdmp.worker.client import ServiceClient
    from gpdmp.worker.local import local_service

    t0 = time.perf_counter()
    env = BallInCupEnvironment(level=settings.level, nthread=1)
    try:
        with tempfile.TemporaryDirectory(prefix="gpdmp-paper-") as tmp, \
                local_service(Path(tmp)) as url, ServiceClient(url) as client:
            run = _Run(seed, settings, env, client, [])
            learning = {"0.37": base["run"]}
            run.store(SKILL, BASE, np.asarray(base["weights"]), base["run"]["nominal_return"],
                      base["run"]["total_rollouts"])
            for length in SEQUENCE:
                out, learning[f"{length:.2f}"] = run.learn(run.start(SKILL, length), length)
                if out.converged:
                    run.store_learned(SKILL, out)
            row = {}
            for method in ("model", "nearest"):
                _, row[method] = run.learn(run.start(SKILL, ADDED, method), ADDED)
            print(f"seed {seed}: headline done at {time.perf_counter() - t0:.0f} s", flush=True)
            return {"seed": seed, "learning": learning, "headline": row,
                    "wall_s": round(time.perf_counter() - t0, 1)}
    finally:
        env.close()


def selection(run: _Run, out: dict) -> dict:
    """IV-D / Figs. 5-6: after adding 0.40, the incremental and the non-incremental database."""
    res: dict[str, Any] = {}
    learned = run.learned_040
    if ADDED not in run.settings.targets:
        start = run.start(SKILL, ADDED)
        learned["model"], out["learning"]["0.40_model"] = run.learn(start, ADDED)
        start = run.start(SKILL, ADDED, "nearest")
        learned["nearest"], out["learning"]["0.40_nearest"] = run.learn(start, ADDED)
    add = learned["model"] if learned["model"].converged else None
    res["added_040"] = "from the model's prediction" if add is not None else None
    if add is not None:
        for skill in (SKILL, REPLICATES):
            run.store_learned(skill, add)
    res["incremental"] = {**run.models(SKILL), "replicate_arm": _arm(run)}
    # Non-incremental: each primitive from the nearest stored one. 0.40 from the nearest
    # (0.37) is the speedup experiment's nearest-start run (same start, seed and streams).
    non = {}
    for length in SEQUENCE:
        o, non[f"{length:.2f}"] = run.learn(run.start(NONINCREMENTAL, length, "nearest"), length)
        if o.converged:
            run.store_learned(NONINCREMENTAL, o)
    if learned["nearest"].converged:
        run.store_learned(NONINCREMENTAL, learned["nearest"])
    non["0.40"] = "the speedup experiment's nearest-start run"
    res["nonincremental"] = {**run.models(NONINCREMENTAL), "learning": non}
    return res


def extrapolation(run: _Run) -> dict:
    """Fig. 7: trajectories at 0.45 m of orders 4 and 3, the selected model, LWR and the
    0.40 m policy; peak speed and acceleration per axis; held-out success rate at 0.45."""
    from gpdmp.dmp import DMP
    from gpdmp.model import PolynomialModel

    lengths, weights = run.database(SKILL)
    # Order 4 as the paper fits it to its database; with K = 4 primitives it is not determined
    # (J = 5), so lstsq's minimum-norm solution is used and order 3 (J = K, interpolating, the
    # highest determined order) is shown beside it.
    candidates = {f"order_{p}": PolynomialModel((p, p)).fit(lengths, weights).predict(
        [EXTRAPOLATE])[0] for p in (4, 3)}
    candidates["selected"] = run.start(SKILL, EXTRAPOLATE).weights
    candidates["lwr"] = run.start(SKILL, EXTRAPOLATE, "lwr").weights
    i40 = np.flatnonzero(np.isclose(lengths, ADDED))
    if i40.size:
        candidates["optimal_040"] = weights[i40[0]]
    res = {"db_lengths": lengths.tolist(), "order_4_note": (
        f"minimum-norm least squares: K = {len(lengths)} primitives < J = 5"
        if len(lengths) < 5 else "least squares"), "limits": {
        "speed": SPEED_LIMIT, "acceleration": ACCEL_LIMIT}, "models": {}}
    for name, w in candidates.items():
        traj = DMP(run.config, w).rollout()
        ok = run.env.heldout_successes(run.config, w, EXTRAPOLATE, run.settings.streams,
                                        run.settings.draws)
        run.sweep_rollouts += ok.size
        peak_v = np.abs(traj.vel).max(axis=0)
        peak_a = np.abs(traj.acc).max(axis=0)
        res["models"][name] = {
            "peak_speed": peak_v.tolist(), "peak_acceleration": peak_a.tolist(),
            "within_limits": bool(peak_v.max() <= SPEED_LIMIT and peak_a.max() <= ACCEL_LIMIT),
            "success_rate_045": float(ok.mean()),
            "t": traj.t[::5].tolist(), "pos": traj.pos[::5].tolist()}
    return res


# ---- the whole run ----------------------------------------------------------------------------

def _versions() -> dict:
    import platform
    from importlib.metadata import version

    import mujoco

    out = {"python": platform.python_version(), "mujoco": mujoco.__version__}
    for pkg in ("numpy", "scipy", "scikit-learn", "fastapi", "gpdmp"):
        try:
            out[pkg] = version(pkg)
        except Exception:  # noqa: BLE001 (a missing distribution is reported, not fatal)
            out[pkg] = None
    return out


def _commit() -> str | None:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=SKILL_FILE.parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def imitation_check(settings: Settings) -> dict:
    """The premise's first half on verdict data: the imitated demonstration at 0.37 m on draws
    0..N-1 of held-out stream ``premise.imitation_stream`` (no sweep uses it)."""
    from gpdmp.environments.ball_in_cup.environment import STREAMS

    spec = _spec()["premise"]
    return {"stream": spec["imitation_stream"],
            **imitation_at(settings.level, STREAMS.heldout(spec["imitation_stream"]),
                           spec["imitation_draws"], BASE)}


def paper(settings: Settings) -> dict:
    """Run every experiment for every seed; the raw per-seed results and the run's metadata."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from gpdmp.environments.ball_in_cup.experiments import protocol
    from gpdmp.environments.ball_in_cup.sim.levels import get_level
    from gpdmp.selection import replicate_noise_scale

    if len(settings.seeds) < 2:
        raise ValueError("the experiments need at least 2 seeds (medians, replicate s)")
    t0 = time.perf_counter()
    all_seeds = settings.headline_seeds
    extra = [s for s in all_seeds if s not in settings.seeds]
    n = len(all_seeds)
    with ProcessPoolExecutor(settings.workers, mp_context=get_context("spawn")) as pool:
        premise = pool.submit(imitation_check, settings)
        print(f"phase A: 0.37 m from the demonstration, {n} seeds", flush=True)
        bases = dict(zip(all_seeds, pool.map(learn_base, all_seeds, [settings] * n),
                         strict=True))
        # s for the replicate arm, fixed before any selection: the full seeds' 0.37 m
        # primitives.
        scale = list(replicate_noise_scale(np.array([bases[s]["weights"]
                                                     for s in settings.seeds])))
        print(f"phase B: experiments per seed (replicate s = {scale}), then the headline on "
              f"{len(extra)} more seeds", flush=True)
        full = pool.map(run_seed, settings.seeds, [settings] * len(settings.seeds),
                        [bases[s] for s in settings.seeds], [scale] * len(settings.seeds))
        more = pool.map(headline_seed, extra, [settings] * len(extra),
                        [bases[s] for s in extra])
        seeds, headline = list(full), list(more)
        imitation = premise.result()
    return {"protocol": protocol.record(),
            "settings": {**dataclasses.asdict(settings),
                         "level": get_level(settings.level).to_dict()},
            "replicate_noise_scale": {"value": scale, "from": f"{BASE} m primitives of seeds "
                                      f"{list(settings.seeds)} (phase A)"},
            "imitation_037": imitation,
            "seeds": seeds, "headline_seeds": headline, "versions": _versions(),
            "commit": _commit(), "wall_s": round(time.perf_counter() - t0, 1)}
