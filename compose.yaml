# Two replicas of the BRDF service on one PostgreSQL database, behind nginx.
#
#   echo "BRDF_DB_PASSWORD=$(openssl rand -hex 16)" > .env
#   echo "BRDF_API_KEYS=$(openssl rand -hex 24)" >> .env
#   docker compose up --build -d
#   curl http://127.0.0.1:8080/v1/ready
#
# - db: PostgreSQL 15; its data in the db-data volume. The replicas wait until it is healthy
#   and apply the schema's migrations at start (one of them does, the other waits).
# - api-1, api-2: the image of the Dockerfile, stateless: rigs, estimators and object rows
#   in the database, object chunks in the shared objects volume (BRDF_OBJECTS_LOCATION; an
#   fsspec URL such as s3://bucket/prefix works as well). A delete on one replica reaches
#   the other's caches through LISTEN/NOTIFY. No port of theirs is published.
# - proxy: nginx on port 8080 of the host, spreading requests over both replicas and
#   retrying an idempotent request on the other one when a replica is down.
#
# Secrets: BRDF_DB_PASSWORD and BRDF_API_KEYS come from .env (never committed); compose
# refuses to start without either. Scale further with more api-N services (and
# their lines in deploy/nginx.conf): replicas x workers x BRDF_DATABASE_POOL_MAX_SIZE must
# stay below the database's max_connections.
name: brdf

x-api: &api
  build: .
  image: brdf-service:latest
  restart: unless-stopped
  environment:
    BRDF_DATABASE_URL: postgresql://brdf:${BRDF_DB_PASSWORD:?set BRDF_DB_PASSWORD in .env}@db:5432/brdf
    BRDF_DATABASE_POOL_MAX_SIZE: "10"
    BRDF_OBJECTS_LOCATION: /data/objects
    # required: on 0.0.0.0 without keys the service refuses to start (writes would be open)
    BRDF_API_KEYS: ${BRDF_API_KEYS:?set BRDF_API_KEYS in .env}
    BRDF_HOST: 0.0.0.0
    BRDF_PORT: "8000"
    BRDF_WORKERS: "2"
  volumes:
    # the image makes /data/objects owned by its user: a new named volume starts so
    - objects:/data/objects
  depends_on:
    db:
      condition: service_healthy
  healthcheck:
    test:
      - CMD
      - python
      - -c
      - "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/v1/ready' % os.environ.get('BRDF_PORT', '8000'), timeout=4)"
    interval: 30s
    timeout: 5s
    start_period: 20s
    retries: 3
  # the server finishes in-flight requests for up to 20 s after SIGTERM
  stop_grace_period: 30s

services:
  db:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: brdf
      POSTGRES_DB: brdf
      POSTGRES_PASSWORD: ${BRDF_DB_PASSWORD:?set BRDF_DB_PASSWORD in .env}
    command: ["postgres", "-c", "max_connections=100"]
    volumes:
      - db-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U brdf -d brdf"]
      interval: 5s
      timeout: 3s
      retries: 20

  api-1: *api
  api-2: *api

  proxy:
    image: nginx:1.27-alpine
    restart: unless-stopped
    ports:
      - "8080:80"
    volumes:
      - ./deploy/nginx.conf:/etc/nginx/conf.d/default.conf:ro
    depends_on:
      api-1:
        condition: service_healthy
      api-2:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1/v1/health"]
      interval: 30s
      timeout: 5s
      retries: 3

volumes:
  db-data:
  objects:
