"""A bare FastAPI app answering GET /predict and GET /primitives with fixed JSON (the bytes the
service answered, from the file GPDMP_BARE_PAYLOADS): the baseline of bench_availability."""

from __future__ import annotations

import json
import os

from fastapi import FastAPI

app = FastAPI()
with open(os.environ["GPDMP_BARE_PAYLOADS"]) as fh:
    _PAYLOADS = json.load(fh)


@app.get("/predict")
async def predict() -> dict:
    return _PAYLOADS["/predict"]


@app.get("/primitives")
async def primitives() -> dict:
    return _PAYLOADS["/primitives"]
