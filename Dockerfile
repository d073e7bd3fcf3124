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
# on every source edit; the editable install points at /app/<package>, which the sources fill.
RUN mkdir gpdmp service worker \
 && touch gpdmp/__init__.py service/__init__.py worker/__init__.py

FROM source AS service
# Editable (-e): migrations/ and assets/skills/ are read from the source tree beside service/
# (service.migrate, service.skills), which a plain wheel install would not ship.
RUN pip install -e '.[service,postgres]'
COPY gpdmp gpdmp
COPY service service
COPY worker worker
COPY migrations migrations
COPY assets assets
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
# Editable for the same reason: assets/ (the MJCF model, the demonstration, the skills).
RUN pip install -e '.[worker]'
COPY gpdmp gpdmp
COPY worker worker
COPY assets assets
RUN useradd --system --uid 10001 gpdmp
USER gpdmp
# No display and no rendering: MuJoCo skips its OpenGL backends, matplotlib writes files only.
ENV MUJOCO_GL=disable MPLBACKEND=Agg
# Exec form: the worker is PID 1 and its SIGTERM handler hands the running job back.
CMD ["gpdmp-worker", "run"]
