# syntax=docker/dockerfile:1
# Two images from one file (docker-compose.yml builds both):
#   --target service  gpdmp-service (API and migrations): the core + [service,postgres], no MuJoCo
#   --target worker   gpdmp-worker (learning jobs): the core + [worker], MuJoCo headless
# Not built on the build machine (it has no Docker engine); tests/test_compose.py checks that
# every module each image runs imports only what its extras declare.

FROM python:3.11-slim AS source
WORKDIR /app
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
# Only what the dependency layers read: they are rebuilt when pyproject.toml changes, not on
# every source edit. Each stage then copies the whole tree (the symlinks gpdmp/service ->
# ../service, ... are copied as links and resolved by the build) and installs it as a plain,
# not editable, install: migrations, assets and the dashboard are package data of the wheel.
COPY pyproject.toml ./
COPY deploy/requirements.py deploy/

FROM source AS service
RUN python deploy/requirements.py service,postgres > /tmp/requirements.txt \
 && pip install -r /tmp/requirements.txt
COPY . .
RUN pip install --no-deps . && rm -rf /app/build
RUN useradd --system --uid 10001 gpdmp && mkdir /data && chown gpdmp /data
USER gpdmp
# The default SQLite file lives here when GPDMP_DATABASE_URL is not set (single container).
ENV GPDMP_DATA_DIR=/data
VOLUME /data
EXPOSE 8000
# Binding to all interfaces needs GPDMP_API_TOKEN (the service refuses to start without it).
# Exec form: the server is PID 1 and gets docker stop's SIGTERM itself.
CMD ["gpdmp-service", "serve", "--host", "0.0.0.0", "--port", "8000"]

FROM source AS worker
RUN python deploy/requirements.py worker > /tmp/requirements.txt \
 && pip install -r /tmp/requirements.txt
COPY . .
RUN pip install --no-deps . && rm -rf /app/build
RUN useradd --system --uid 10001 gpdmp
USER gpdmp
# No display and no rendering: MuJoCo skips its OpenGL backends, matplotlib writes files only.
ENV MUJOCO_GL=disable MPLBACKEND=Agg
# Exec form: the worker is PID 1 and its SIGTERM handler hands the running job back.
CMD ["gpdmp-worker", "run"]
