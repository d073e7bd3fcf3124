# The scaled-out system: PostgreSQL, a one-shot migration, N API replicas behind one nginx, and M
# workers that reach the API through nginx with a URL and a token (never database credentials).
#
#   new() { python3 -c 'import secrets; print("gpdmp_" + secrets.token_urlsafe(32))'; }
#   printf 'GPDMP_API_TOKEN=%s\nGPDMP_WORKER_TOKEN=%s\n' "$(new)" "$(new)" > .env
#   docker compose up -d --build --scale api=3 --scale worker=2
#   gpdmp-worker submit --service http://127.0.0.1:8000 --token "$TOKEN" --length 0.40 --wait
#
# GPDMP_API_TOKEN is the bootstrap admin token (yours); the workers get GPDMP_WORKER_TOKEN,
# which worker-token stores with scope `worker` (the job protocol and reads: a worker cannot
# retract primitives, cancel jobs or change skills). Revoke it with
# `docker compose run --rm migrate gpdmp-service token revoke compose-workers` (then choose a
# new name and token: names are never reused).
#
# Start order: db healthy -> migrate exits 0 -> worker-token exits 0, api healthy -> proxy
# healthy -> workers.
# Not run on the build machine (it has no Docker engine); tests/test_compose.py checks this file
# against the real command-line parsers, settings and deploy/nginx.conf.

x-database-url: &database-url postgresql+psycopg://gpdmp:gpdmp@db:5432/gpdmp
x-service-image: &service-image
  build: {context: ., target: service}   # Dockerfile: the API and migrations, no MuJoCo
  image: gpdmp-service:local

services:
  db:
    image: postgres:16.6
    # Each API process may open 50 connections (GPDMP_THREADS 32 + GPDMP_READ_SESSIONS 16 + 2
    # for /health, service/config.py); 400 leave room for --scale api=6 (one process per
    # replica) and the migration. No host port: only this network reaches it.
    command: ["postgres", "-c", "max_connections=400"]
    environment:
      POSTGRES_USER: gpdmp
      POSTGRES_PASSWORD: gpdmp
      POSTGRES_DB: gpdmp
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U gpdmp -d gpdmp"]
      interval: 2s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  migrate:  # its own step: several API replicas must never race to migrate (service/README.md)
    <<: *service-image
    command: ["gpdmp-service", "migrate"]
    environment:
      GPDMP_DATABASE_URL: *database-url
    depends_on:
      db: {condition: service_healthy}
    restart: "no"

  worker-token:  # one-shot: .env's GPDMP_WORKER_TOKEN as a worker-scoped token (a no-op rerun)
    <<: *service-image
    command: ["gpdmp-service", "token", "create", "--name", "compose-workers", "--scope",
              "worker", "--from-env", "WORKER_TOKEN"]
    environment:
      GPDMP_DATABASE_URL: *database-url
      WORKER_TOKEN: ${GPDMP_WORKER_TOKEN:?set GPDMP_WORKER_TOKEN in .env}
    depends_on:
      migrate: {condition: service_completed_successfully}
    restart: "no"

  api:
    <<: *service-image
    # One uvicorn process per replica: `--scale api=N` is then the process count, and nginx
    # spreads requests over all of them. 0.0.0.0 is refused without GPDMP_API_TOKEN.
    command: ["gpdmp-service", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "1"]
    environment:
      GPDMP_DATABASE_URL: *database-url
      GPDMP_API_TOKEN: ${GPDMP_API_TOKEN:?set GPDMP_API_TOKEN in .env}
      GPDMP_JOB_LEASE_SECONDS: ${GPDMP_JOB_LEASE_SECONDS:-60}
      GPDMP_JOB_MAX_ATTEMPTS: ${GPDMP_JOB_MAX_ATTEMPTS:-3}
    expose: ["8000"]  # no host port: replicas could not share one; the proxy publishes 8000
    depends_on:
      db: {condition: service_healthy}
      migrate: {condition: service_completed_successfully}
    healthcheck:
      # The service image has no HTTP client library: the standard library's. /health needs no
      # token and answers 503 when the database is unreachable (urlopen raises).
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=3)"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 10s
    restart: unless-stopped

  proxy:
    image: nginx:1.28.0-alpine   # >= 1.27.3 for `server ... resolve` (deploy/nginx.conf)
    volumes: ["./deploy/nginx.conf:/etc/nginx/nginx.conf:ro"]
    ports: ["8000:8080"]         # the one published port: http://127.0.0.1:8000 on the host
    depends_on:
      api: {condition: service_healthy}
    healthcheck:
      # Through the proxy to a replica: healthy only when a request can get all the way.
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8080/health"]
      interval: 5s
      timeout: 5s
      retries: 12
    restart: unless-stopped

  worker:
    build: {context: ., target: worker}   # Dockerfile: MuJoCo, headless
    image: gpdmp-worker:local
    # Settings from the environment (worker.jobs_cli.WorkerSettings). --retry-for rides out an
    # API restart; the container's restart policy covers anything longer.
    command: ["gpdmp-worker", "run", "--retry-for", "300"]
    environment:
      GPDMP_SERVICE_URL: http://proxy:8080
      # Least privilege: the worker-scoped token, never the admin one.
      GPDMP_API_TOKEN: ${GPDMP_WORKER_TOKEN:?set GPDMP_WORKER_TOKEN in .env}
    depends_on:
      proxy: {condition: service_healthy}
      worker-token: {condition: service_completed_successfully}
    # SIGTERM hands the running job back at the next rollout (a fraction of a second); the
    # grace period only matters if a final complete is still in flight.
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  pgdata:
