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
COPY pyproject.toml README.md ./
# Empty packages first, so the dependency layer is rebuilt only when pyproject.toml changes, not
# on every source edit. Each stage then installs the real sources over them as a plain (not
# editable) install: migrations, assets and the dashboard are package data of the wheel.
RUN mkdir gpdmp service worker migrations assets \
 && touch gpdmp/__init__.py service/__init__.py worker/__init__.py \
          migrations/__init__.py assets/__init__.py \
 && mkdir service/routes worker/sim worker/experiments \
 && touch service/routes/__init__.py worker/sim/__init__.py worker/experiments/__init__.py

FROM source AS service
RUN pip install '.[service,postgres]'
COPY gpdmp gpdmp
COPY service service
COPY worker worker
COPY migrations migrations
COPY assets assets
RUN pip install --no-deps --force-reinstall . && rm -rf /app/build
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
RUN pip install '.[worker]'
COPY gpdmp gpdmp
COPY service service
COPY worker worker
COPY migrations migrations
COPY assets assets
RUN pip install --no-deps --force-reinstall . && rm -rf /app/build
RUN useradd --system --uid 10001 gpdmp
USER gpdmp
# No display and no rendering: MuJoCo skips its OpenGL backends, matplotlib writes files only.
ENV MUJOCO_GL=disable MPLBACKEND=Agg
# Exec form: the worker is PID 1 and its SIGTERM handler hands the running job back.
CMD ["gpdmp-worker", "run"]
