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

# The base of both stages. Real builds use the official image; scripts/test-image builds
# on a stand-in made from Debian packages where no registry of base images is reachable.
ARG BASE_IMAGE=python:3.11-slim
# The image of the viewer's npm stage (any image with node and npm).
ARG NODE_IMAGE=node:20-slim

# -- build: install the project and its pinned dependency ranges into a venv ------------
FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml ./
# The dependencies in a layer of their own, keyed on pyproject.toml only: a change of the
# sources reinstalls the project (seconds), not its dependencies (minutes).
RUN python -m venv /opt/venv \
    && /opt/venv/bin/pip install --upgrade pip \
    && python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
    && /opt/venv/bin/pip install -r /tmp/requirements.txt
COPY README.md ./
COPY models ./models
COPY service ./service
COPY client ./client
RUN /opt/venv/bin/pip install --no-deps .

# -- viewer: its npm libraries from package-lock.json, served under /viewer/vendor/ -------
FROM ${NODE_IMAGE} AS viewer
WORKDIR /src
COPY package.json package-lock.json ./
# --omit=dev: the devDependencies (@redocly/cli, the spec's linter) are for the tests only.
RUN npm ci --omit=dev --ignore-scripts --no-audit --no-fund

# -- runtime: the venv and the viewer's libraries, run as an unprivileged user -------------
FROM ${BASE_IMAGE}
# NUMBA_CACHE_DIR: numba keeps its compiled kernels (cache=True) beside their sources or in
# the user's cache directory; neither is writable here (root's /opt/venv, no home), and
# without a writable place importing a cached kernel fails. /tmp is writable wherever the
# service runs (it spools uploads there).
ENV PATH=/opt/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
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
    && mkdir -p /data/objects \
    && chown -R brdf:brdf /data
COPY --from=build /opt/venv /opt/venv
COPY --from=viewer /src/node_modules /opt/viewer/node_modules
# The ownership above is set before VOLUME: a new named volume starts with it.
VOLUME ["/data"]
WORKDIR /data
# Numeric: Kubernetes' runAsNonRoot can verify a uid, not a user name (it refuses to start
# a pod whose image names its user); 10001 is the brdf user and group made above.
USER 10001:10001
EXPOSE 8000
# Ready means the store is open; urllib raises (exit status 1) on a refused
# connection, a timeout or any non-2xx answer, so no curl is needed. /v1/ready needs no
# key; it is asked on 127.0.0.1, so keep BRDF_HOST at 0.0.0.0 (or 127.0.0.1).
# Exec form (no shell in between: hadolint DL3025 style, and signals reach python).
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/v1/ready' % os.environ.get('BRDF_PORT', '8000'), timeout=4)"]
# Exec form: the server is PID 1 and gets SIGTERM from `docker stop` (graceful shutdown).
CMD ["brdf-service"]
