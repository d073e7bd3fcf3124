# Scale-out: PostgreSQL, a one-shot migration, then N API containers (docker compose up --scale
# api=3 behind a load balancer of your choice). Set GPDMP_API_TOKEN in .env. Untested here.
services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: gpdmp
      POSTGRES_PASSWORD: gpdmp
      POSTGRES_DB: gpdmp
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U gpdmp"]
      interval: 2s
      retries: 30

  migrate:  # migrations are their own step: several API processes must never race to run them
    build: .
    command: ["gpdmp-service", "migrate"]
    environment:
      GPDMP_DATABASE_URL: postgresql+psycopg://gpdmp:gpdmp@db:5432/gpdmp
    depends_on:
      db: {condition: service_healthy}

  api:
    build: .
    command: ["gpdmp-service", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
    environment:
      GPDMP_DATABASE_URL: postgresql+psycopg://gpdmp:gpdmp@db:5432/gpdmp
      GPDMP_API_TOKEN: ${GPDMP_API_TOKEN:?set GPDMP_API_TOKEN}
    ports: ["8000:8000"]
    depends_on:
      migrate: {condition: service_completed_successfully}
    healthcheck:
      test: ["CMD", "python", "-c", "import httpx; httpx.get('http://127.0.0.1:8000/health').raise_for_status()"]
      interval: 5s

volumes:
  pgdata:
