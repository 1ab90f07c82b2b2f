# CPU image serving the shipped model on port 8000.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/app/numba-cache \
    NAHACO_MODEL_STORE=/app/model_store

WORKDIR /app
COPY pyproject.toml README.md ./
COPY service ./service
COPY model_store ./model_store

# torch==2.13.0 comes from the CPU wheel index; everything else from PyPI.
RUN pip install --extra-index-url https://download.pytorch.org/whl/cpu . \
    && useradd --create-home --uid 10001 nahaco \
    && mkdir -p "$NUMBA_CACHE_DIR" && chown nahaco "$NUMBA_CACHE_DIR"

USER 10001
# The kernels compiled into the image: a container on a CPU of the build machine's kind
# is ready in seconds, not the minutes a first compile takes; on another kind numba
# compiles again at start-up and caches beside these.
RUN python -m service compile
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=3s --start-period=60s \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2)"]
CMD ["python", "-m", "service", "serve", "--host", "0.0.0.0"]
