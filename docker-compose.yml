# vsss-league at scale: the web service and one tournament runner on PostgreSQL, the runner
# playing its batches as Ray tasks on a cluster of any size (README: "Running at scale").
#
#   echo "RAY_AUTH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(32))')" > .env
#   docker compose build
#   docker compose up -d --scale ray-worker=4
#
# Every container of our image mounts the one volume vsss-data at /data (VSSS_DATA_DIR): the
# API stores uploaded bundles in /data/bundles and the runner trajectories in
# /data/trajectories, and a Ray worker loads a bundle by the path the league stored, so the
# paths must resolve alike everywhere. tests/test_compose.py checks this file against the code.
name: vsss-league

x-vsss: &vsss
  image: vsss-league:latest
  build: .
  init: true  # reaps Ray's processes and forwards SIGTERM
  restart: unless-stopped

# Ray nodes: the runner is one too (a driver needs a raylet on its own host); the object store
# is sized to fit in the shared memory given, so that Ray keeps it there rather than in /tmp
x-ray-node: &ray-node
  <<: *vsss
  shm_size: 1gb

x-vsss-env: &vsss-env
  VSSS_DATA_DIR: /data
  VSSS_DATABASE_URL: ${VSSS_DATABASE_URL:-postgresql+psycopg://vsss:vsss@postgres:5432/vsss}

# Ray's token authentication: every node and the driver present the same token
x-ray-env: &ray-env
  RAY_AUTH_MODE: token
  RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:?put RAY_AUTH_TOKEN=<a long random string> in .env}
  RAY_USAGE_STATS_ENABLED: "0"

services:
  postgres:
    image: postgres:17
    restart: unless-stopped
    environment:
      POSTGRES_USER: vsss
      POSTGRES_PASSWORD: vsss  # reachable only on this project's network: no published port
      POSTGRES_DB: vsss
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "--username=vsss", "--dbname=vsss"]
      interval: 5s
      timeout: 5s
      retries: 12

  ray-head:
    <<: *ray-node
    # no CPUs: tasks run on the workers only
    command: ["ray", "start", "--head", "--port=6379", "--num-cpus=0",
              "--dashboard-host=0.0.0.0", "--object-store-memory=500000000", "--block"]
    environment: *ray-env
    healthcheck:
      test: ["CMD", "ray", "status", "--address=ray-head:6379"]
      interval: 10s
      timeout: 10s
      retries: 6
      start_period: 30s

  # scalable: `docker compose up -d --scale ray-worker=N` (so no container_name, no host port);
  # each runs RAY_WORKER_CPUS batches at a time (one core each): N x that is the host's share
  ray-worker:
    <<: *ray-node
    command: ["ray", "start", "--address=ray-head:6379", "--num-cpus=${RAY_WORKER_CPUS:-2}",
              "--object-store-memory=500000000", "--block"]
    environment:
      <<: [*vsss-env, *ray-env]
    volumes:
      - vsss-data:/data
    depends_on:
      ray-head:
        condition: service_healthy

  # the tournament worker, joined to the cluster as a node without CPUs; after the API, which
  # migrates the database before it listens (one migration at a time)
  runner:
    <<: *ray-node
    command: ["sh", "-c", "ray start --address=ray-head:6379 --num-cpus=0
              --object-store-memory=500000000
              && exec vsss worker --executor ray --address ray-head:6379"]
    environment:
      <<: [*vsss-env, *ray-env]
    volumes:
      - vsss-data:/data
    stop_grace_period: 90s  # SIGTERM: the batches in flight finish and are recorded
    depends_on:
      postgres:
        condition: service_healthy
      ray-head:
        condition: service_healthy
      api:
        condition: service_healthy

  api:
    <<: *vsss
    # the match pages' replay viewer is served by the app itself, on this one port
    command: ["vsss", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
    environment: *vsss-env
    ports:
      - "8000:8000"
    volumes:
      - vsss-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request;
             urllib.request.urlopen('http://127.0.0.1:8000/openapi.json', timeout=5)"]
      interval: 10s
      timeout: 10s
      retries: 6
      start_period: 30s
    depends_on:
      postgres:
        condition: service_healthy

volumes:
  pgdata:
  vsss-data:
