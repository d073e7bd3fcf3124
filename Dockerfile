# The primitive database service (gpdmp-service). Untested here: no Docker on the build machine.
FROM python:3.11-slim
WORKDIR /app
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 GPDMP_DATA_DIR=/data
COPY pyproject.toml README.md ./
COPY gpdmp gpdmp
COPY service service
COPY worker worker
COPY migrations migrations
COPY assets assets
# Editable install: migrations/ and assets/skills/ are read from the source tree next to service/.
RUN pip install --no-cache-dir -e '.[postgres]'
VOLUME /data
EXPOSE 8000
# Binding to all interfaces needs GPDMP_API_TOKEN (the service refuses to start without it).
CMD ["gpdmp-service", "serve", "--host", "0.0.0.0", "--port", "8000"]
