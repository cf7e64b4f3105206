# syntax=docker/dockerfile:1
# The production image of the BRDF estimation service.
#
#   docker build -t brdf-service .
#   docker run -p 8000:8000 -v brdf-data:/data --env-file brdf.env brdf-service
#
# The viewer is at http://<host>:8000/viewer/ (its npm libraries are installed in the
# image from package-lock.json) and Swagger UI at /docs; neither loads anything from
# outside the image.
#
# Settings come from BRDF_* variables (BRDF_PORT, BRDF_WORKERS, BRDF_API_KEYS, ...);
# the store lives in the /data volume. No key is baked in: pass BRDF_API_KEYS at run time
# (an env file such as brdf.env keeps it out of shell history). The image binds 0.0.0.0,
# so without keys the server refuses to start (writes would be open to anyone who can
# reach it); BRDF_ALLOW_OPEN_WRITES=1 says that is intended (e.g. behind a gateway that
# authenticates).
#
# Workers and BLAS threads: with BRDF_WORKERS=N > 1 the server gives each worker's BLAS
# pool cores // N threads (OPENBLAS_NUM_THREADS, OMP_NUM_THREADS, MKL_NUM_THREADS), counted
# from the CPUs the container may run on (--cpuset-cpus). A CPU quota (--cpus) does not
# show there: under a quota set OPENBLAS_NUM_THREADS=quota // N yourself (an explicit
# value always wins).
#
# Stopping: on SIGTERM the server finishes in-flight requests for up to 20 s; give it that
# time (docker stop --time 30, or stop_grace_period: 30s in compose; the default 10 s
# cuts long image requests short).

# -- build: install the project and its pinned dependency ranges into a venv ------------
FROM python:3.11-slim AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY models ./models
COPY service ./service
COPY client ./client
RUN python -m venv /opt/venv \
    && /opt/venv/bin/pip install --upgrade pip \
    && /opt/venv/bin/pip install .

# -- viewer: its npm libraries from package-lock.json, served under /viewer/vendor/ -------
FROM node:20-slim AS viewer
WORKDIR /src
COPY package.json package-lock.json ./
RUN npm ci --ignore-scripts --no-audit --no-fund

# -- runtime: the venv and the viewer's libraries, run as an unprivileged user -------------
FROM python:3.11-slim
ENV PATH=/opt/venv/bin:$PATH \
    BRDF_VIEWER_VENDOR_DIR=/opt/viewer/node_modules \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    BRDF_HOST=0.0.0.0 \
    BRDF_PORT=8000 \
    BRDF_WORKERS=1 \
    BRDF_DATA_DIR=/data
RUN groupadd --system --gid 10001 brdf \
    && useradd --system --uid 10001 --gid brdf --no-create-home \
       --home-dir /nonexistent --shell /usr/sbin/nologin brdf \
    && mkdir /data \
    && chown brdf:brdf /data
COPY --from=build /opt/venv /opt/venv
COPY --from=viewer /src/node_modules /opt/viewer/node_modules
# The ownership above is set before VOLUME: a new named volume starts with it.
VOLUME ["/data"]
WORKDIR /data
USER brdf:brdf
EXPOSE 8000
# Ready means the store is open; urllib raises (exit status 1) on a refused
# connection, a timeout or any non-2xx answer, so no curl is needed. /v1/ready needs no
# key; it is asked on 127.0.0.1, so keep BRDF_HOST at 0.0.0.0 (or 127.0.0.1).
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD python -c "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/v1/ready' % os.environ.get('BRDF_PORT', '8000'), timeout=4)"
# Exec form: the server is PID 1 and gets SIGTERM from `docker stop` (graceful shutdown).
CMD ["brdf-service"]
