"""HTTP client of the primitive database service, as the worker uses it (httpx).

Errors from the service (4xx/5xx) raise `ServiceError` with the service's own message, so a
command line can print it as it is.
"""

from __future__ import annotations

from typing import Any

import httpx
import numpy as np

from gpdmp.dmp import DMP, DMPConfig


class ServiceError(RuntimeError):
    """The service answered with an error status; ``status`` and ``detail`` as it sent them."""

    def __init__(self, status: int, detail: Any) -> None:
        super().__init__(f"service answered {status}: {detail}")
        self.status = status
        self.detail = detail


class ServiceClient:
    """Thin synchronous client: ``ServiceClient("http://127.0.0.1:8000", token=None)``."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 30.0) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=base_url, headers=headers, timeout=timeout)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> ServiceClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, method: str, path: str, **kwargs: Any) -> Any:
        response = self._http.request(method, path, **kwargs)
        if response.is_error:
            try:
                detail = response.json().get("detail", response.text)
            except ValueError:
                detail = response.text
            raise ServiceError(response.status_code, detail)
        return response.json()

    def health(self) -> dict:
        return self._call("GET", "/health")

    def skill(self, name: str) -> dict:
        return self._call("GET", f"/skills/{name}")

    def dmp_config(self, skill: str) -> DMPConfig:
        """The skill's DMP configuration, which every stored primitive shares."""
        return DMPConfig.from_dict(self.skill(skill)["dmp"])

    def post_primitive(self, skill: str, task: dict, dmp: DMP, *, source: str = "learned",
                       reward: float | None = None, rollouts: int | None = None,
                       idempotency_key: str | None = None) -> dict:
        """Store a primitive; returns the service's answer (primitive + new model version)."""
        body = {"skill": skill, "task": task, "weights": dmp.to_dict()["weights"],
                "source": source, "reward": reward, "rollouts": rollouts}
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._call("POST", "/primitives", json=body, headers=headers)

    def primitives_at(self, skill: str, task: dict[str, float]) -> list[dict]:
        """Stored (not retracted) primitives whose scalar task parameters equal ``task``."""
        params = {"skill": skill}
        for name, value in task.items():
            params[f"{name}_min"] = params[f"{name}_max"] = value
        return self._call("GET", "/primitives", params=params)["items"]

    def predict(self, skill: str, task: dict, method: str = "model") -> dict:
        return self._call("GET", "/predict", params={"skill": skill, "method": method, **task})

    def predicted_dmp(self, skill: str, task: dict, method: str = "model",
                      config: DMPConfig | None = None) -> tuple[DMP, dict]:
        """The predicted starting policy as a DMP, and the raw prediction; ``config`` is the
        skill's DMP config if the caller has it already (else it is fetched)."""
        pred = self.predict(skill, task, method)
        config = config if config is not None else self.dmp_config(skill)
        weights = np.array([pred["weights"][d] for d in config.dims], dtype=float)
        return DMP(config, weights), pred

    def model(self, skill: str) -> dict:
        return self._call("GET", "/model", params={"skill": skill})

    # ---- validity evaluations (gpdmp-worker validate) -------------------------------------------

    def model_version(self, skill: str, version: int | None = None) -> dict:
        """GET /model: model version ``version`` of the skill in full (default: the current)."""
        params = {"skill": skill} if version is None else {"skill": skill, "version": version}
        return self._call("GET", "/model", params=params)

    def predict_version(self, skill: str, task: dict, version: int,
                        method: str = "model") -> dict:
        """GET /predict from model version ``version``, whatever is inserted meanwhile."""
        return self._call("GET", "/predict", params={"skill": skill, "method": method,
                                                     "version": version, **task})

    def post_validity(self, body: dict) -> dict:
        """POST /model/validity: store a validity evaluation; returns it with its id."""
        return self._call("POST", "/model/validity", json=body)
