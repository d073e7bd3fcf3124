"""A client of the service over HTTP: create a skill, insert primitives, read the model's
selected orders, predict a new task (every method), retract a primitive.

    python examples/http_client.py                         # starts a local service on a
                                                           # temporary SQLite file, then stops it
    python examples/http_client.py http://127.0.0.1:8000   # or talks to yours (with
                                                           # GPDMP_API_TOKEN if it needs one)

It works in its own skill, ``example-line`` (created if missing), so it never adds to another
skill's model; run again, it inserts nothing twice (an Idempotency-Key per primitive). Only
httpx and the core (for the stand-in primitives, examples/core_alone.py); the requests and
answers: docs/service.md, and /docs of a running service.
"""

from __future__ import annotations

import os
import sys
import tempfile
from contextlib import ExitStack
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from core_alone import demonstration, synthetic_primitives  # noqa: E402

from gpdmp import imitate  # noqa: E402

SKILL = "example-line"
LENGTHS = (0.33, 0.34, 0.37, 0.40)


def skill_definition(config: dict) -> dict:
    """What POST /skills takes: the task's parameters and the DMP configuration every
    primitive of the skill shares."""
    return {"name": SKILL, "description": "examples/http_client.py: synthetic primitives",
            "parameters": [{"name": "length", "unit": "m", "limits": [0.2, 0.6],
                            "nominal": [0.3, 0.45]}],
            "dmp": config}


def run(http: httpx.Client) -> None:
    print("health:", http.get("/health").raise_for_status().json())
    dmp = imitate(*demonstration(), dims=("y", "z"))
    if http.get(f"/skills/{SKILL}").status_code == 404:
        http.post("/skills", json=skill_definition(dmp.config.to_dict())).raise_for_status()
        print(f"created skill {SKILL}")

    for length, weights in zip(LENGTHS, synthetic_primitives(dmp, np.array(LENGTHS)),
                               strict=True):
        body = {"skill": SKILL, "task": {"length": length}, "source": "learned",
                "weights": {"y": weights[0].tolist(), "z": weights[1].tolist()},
                "reward": 0.95, "rollouts": 30}
        answer = http.post("/primitives", json=body,
                           headers={"Idempotency-Key": f"{SKILL}-{length}"}).raise_for_status()
        stored = answer.json()
        print(f"l = {length} m: primitive {stored['primitive']['id']} -> model "
              f"v{stored['model_version']['version']}, orders "
              f"{stored['model_version']['orders']}")

    model = http.get("/model", params={"skill": SKILL}).raise_for_status().json()
    print(f"model v{model['version']}: K = {model['n_primitives']}, orders {model['orders']}")
    for method in ("model", "lwr", "gpr", "nearest"):
        predicted = http.get("/predict", params={"skill": SKILL, "length": 0.42,
                                                 "method": method}).raise_for_status().json()
        y = np.array(predicted["weights"]["y"])
        print(f"predict l = 0.42 m, {method:>7}: extrapolation {predicted['extrapolation']}, "
              f"|w_y| = {np.linalg.norm(y):.0f}")

    # Bad input is a 422 naming the field; nothing is stored.
    refused = http.get("/predict", params={"skill": SKILL, "length": "long"})
    print(f"predict length=long: {refused.status_code} {refused.json()['detail'][0]['loc']}")


def main(argv: list[str]) -> int:
    token = os.environ.get("GPDMP_API_TOKEN")
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with ExitStack() as stack:
        if argv:
            url = argv[0]
        else:  # a service of our own, as gpdmp.worker.local starts one for the main job
            from gpdmp.worker.local import local_service

            data = Path(stack.enter_context(tempfile.TemporaryDirectory()))
            url = stack.enter_context(local_service(data / "data"))
            headers = {}
        print(f"service at {url}")
        with httpx.Client(base_url=url, headers=headers, timeout=30.0) as http:
            run(http)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
