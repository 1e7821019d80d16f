# The vsss-league image. Every service of docker-compose.yml runs it (the web service, the
# tournament runner and the Ray nodes), so the code, Ray's version and every path are the same
# in each container: a bundle path or a trajectory path stored by one resolves in all.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/opt/numba-cache

# The builder's pip configuration, for both installs below: unset unless passed, as in
# `docker compose build --build-arg PIP_EXTRA_INDEX_URL=...`.
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL

# torch first and pinned (as the Makefile does), so that resolving the project never pulls
# another build of it. These containers have no GPU: a CPU-only build of torch 2.13.0 is the
# one they want, and which build pip finds is the builder's pip configuration (an index that
# serves CPU-only wheels, given as one of the build arguments above).
RUN pip install torch==2.13.0

WORKDIR /src
COPY pyproject.toml README.md ./
COPY arena arena
COPY agents agents
COPY analytics analytics
COPY league league
COPY web web
COPY cli cli
# the smoke test: the command line runs, and the shipped bundles and migrations came along
RUN pip install '.[ray,postgres]' \
    && vsss --help > /dev/null \
    && python -c "from agents.registry import shipped_bundles; assert shipped_bundles(), \
'the shipped bundles are missing from the installed package (package-data)'" \
    && python -c "from league.db import MIGRATIONS; assert any(MIGRATIONS.glob('versions/*.py'))" \
    && python -c "import agents.scripted; agents.scripted.warm()"
# (the last line compiles the arena's and the scripted team's numba kernels into
# NUMBA_CACHE_DIR, so that no container's first match waits for the compiler: arena/jit.py)

# not root; /data is made here so that a fresh named volume mounted on it is the user's too
# (and the compiled kernels are the user's, for any it must compile anew)
RUN useradd --create-home --uid 1000 vsss \
    && mkdir /data \
    && chown vsss:vsss /data \
    && chown -R vsss:vsss /opt/numba-cache
USER vsss
# the same working directory everywhere: Ray workers run in their raylet's, like any command
WORKDIR /data
ENV VSSS_DATA_DIR=/data

EXPOSE 8000
# alone, with its SQLite database in /data: docker run -p 8000:8000 -v vsss-data:/data IMAGE
CMD ["vsss", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-viewer"]
