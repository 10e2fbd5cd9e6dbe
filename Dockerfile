# FeedNav service image (also runs the simulator: entrypoint python -m simulator.live).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY api_schema ./api_schema
COPY adapters ./adapters
COPY fusion ./fusion
COPY service ./service
COPY simulator ./simulator
COPY config ./config
# numba caches the compiled kernels here (the installed package is not the service's to write)
ENV NUMBA_CACHE_DIR=/var/cache/feednav/numba
RUN pip install . && useradd --system --uid 10001 feednav \
    && mkdir -p /var/lib/feednav/captures "$NUMBA_CACHE_DIR" \
    && chown -R feednav /var/lib/feednav /var/cache/feednav
USER feednav
# compile the numerical kernels once, into the image (from /, so the installed package)
RUN cd / && python -m fusion.warmup
EXPOSE 8080
HEALTHCHECK --interval=5s --timeout=3s --retries=6 \
  CMD python -c "import urllib.request as u; u.urlopen('http://127.0.0.1:8080/readyz', timeout=2)"
ENTRYPOINT ["feednav"]
CMD ["run", "--config", "/app/config/feednav.example.toml"]
