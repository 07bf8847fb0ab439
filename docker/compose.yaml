# The scaled-out service: one API, N workers (`docker compose up --scale worker=4`), Redis as the
# queue, PostgreSQL as the job store, and one volume with the media that all of them share.
#   REWRITE_API_KEYS=secret-key docker compose -f docker/compose.yaml up --build
# The API answers on http://localhost:8000 (OpenAPI docs at /docs).

x-rewrite: &rewrite
  image: video-rewrite:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment:
    REWRITE_DATA_DIR: /data
    REWRITE_QUEUE_URL: redis://redis:6379/0
    REWRITE_DATABASE_URL: postgresql://rewrite:rewrite@postgres:5432/rewrite
    REWRITE_API_KEYS: ${REWRITE_API_KEYS:?set REWRITE_API_KEYS to one or more comma-separated API keys}
  volumes:
    - media:/data
  depends_on:
    redis:
      condition: service_healthy
    postgres:
      condition: service_healthy
  restart: unless-stopped

services:
  api:
    <<: *rewrite
    command: ["rewrite", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "0"]
    ports:
      - "8000:8000"

  worker:
    <<: *rewrite
    command: ["rewrite", "worker"]
    # A worker has no HTTP port; /readyz of the API counts the workers that check in.
    healthcheck:
      disable: true
    stop_grace_period: 30s  # SIGTERM hands a running job back to the queue
    deploy:
      replicas: 2

  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: rewrite
      POSTGRES_PASSWORD: rewrite
      POSTGRES_DB: rewrite
    volumes:
      - postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "rewrite"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

volumes:
  media:
  redis:
  postgres:
