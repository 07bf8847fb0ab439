# video-rewrite service image: `rewrite serve` (API + embedded workers) by default; docker/compose.yaml
# runs the API and the workers as separate services on Redis + PostgreSQL with this same image.
# Build from the repository root:  docker build -f docker/Dockerfile -t video-rewrite .

FROM python:3.11-slim AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/venv
WORKDIR /src
# The dependencies pyproject.toml declares first, in their own layer (kept while only the code
# changes), then the package itself without them. Nothing is downloaded at run time: the models
# are in the repository (models/, copied below).
COPY pyproject.toml ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
        > requirements.txt \
    && /opt/venv/bin/pip install -r requirements.txt
COPY README.md ./
COPY rewrite ./rewrite
COPY app ./app
RUN /opt/venv/bin/pip install --no-deps . && /opt/venv/bin/pip check

FROM python:3.11-slim
LABEL org.opencontainers.image.title="video-rewrite" \
      org.opencontainers.image.description="Video Rewrite lip-sync job service" \
      org.opencontainers.image.licenses="Apache-2.0"
# Non-root, and one thread per numeric library per worker process (each worker runs one job).
RUN useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin rewrite \
    && mkdir -p /data && chown rewrite:rewrite /data
COPY --from=build /opt/venv /opt/venv
COPY models /opt/video-rewrite/models
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    OMP_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1 \
    REWRITE_MODELS_DIR=/opt/video-rewrite/models \
    REWRITE_DATA_DIR=/data \
    NUMBA_CACHE_DIR=/opt/video-rewrite/numba-cache
# Compile the aligner's numba kernels into the image: otherwise every new container compiles them
# in its workers' warm-up (20-56 s measured on 2 busy cores; with them compiled, the warm-up's
# alignment takes ~2.6 s). numba's cache is keyed by the CPU model: on hosts with another CPU than
# the build machine's, the first warm-up compiles again. numba uses a cache directory only if it
# may write there: the chown.
RUN python -c "from rewrite.pipeline import warm_up; warm_up()" \
    && chown -R rewrite:rewrite /opt/video-rewrite/numba-cache
USER rewrite
WORKDIR /data
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]
# API keys come from REWRITE_API_KEYS or REWRITE_API_KEYS_FILE (docs/service.md).
CMD ["rewrite", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
