#!/usr/bin/env bash
# A local PostgreSQL for the tests, on loopback: installs Debian's postgresql when it is
# missing, starts (or creates) a cluster, makes the role and database vsss_test, and prints
# the URL for VSSS_TEST_POSTGRES_URL on stdout (everything else goes to stderr).
#
#   export VSSS_TEST_POSTGRES_URL="$(.ci/postgres-setup.sh)"
#
# Safe to run again: what exists is kept (the role's password is set again). Needs root or
# passwordless sudo, and apt-get when PostgreSQL is not installed yet: without them it exits
# with status 3 (nothing can be done here); any other failure is status 1.
set -euo pipefail

ROLE=vsss
PASSWORD=vsss-test  # a throwaway role on a loopback-only test server
DATABASE=vsss_test

say() { echo "postgres-setup: $*" >&2; }

if [ "$(id -u)" -eq 0 ]; then
  SUDO=""
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  SUDO="sudo -n"
else
  say "needs root or passwordless sudo"
  exit 3
fi

server_versions() { ls /usr/lib/postgresql/*/bin/postgres 2>/dev/null | cut -d/ -f5 | sort -n; }

if ! command -v pg_ctlcluster >/dev/null 2>&1 || [ -z "$(server_versions)" ]; then
  if ! command -v apt-get >/dev/null 2>&1; then
    say "PostgreSQL is not installed and there is no apt-get to install it"
    exit 3
  fi
  say "installing Debian's postgresql"
  $SUDO apt-get update -q >&2
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q postgresql >&2
fi

# the cluster: the first one pg_lsclusters lists, else a new "main" of the newest server
cluster="$(pg_lsclusters --no-header 2>/dev/null | head -n 1 || true)"
if [ -z "$cluster" ]; then
  version="$(server_versions | tail -n 1)"
  say "creating cluster $version/main"
  $SUDO pg_createcluster "$version" main >&2
  cluster="$(pg_lsclusters --no-header | head -n 1)"
fi
read -r version name port status _ <<<"$cluster"
case "$status" in
  online*) ;;
  *)
    say "starting cluster $version/$name on port $port"
    $SUDO pg_ctlcluster "$version" "$name" start >&2
    ;;
esac
for _ in $(seq 1 30); do
  pg_isready -q -h 127.0.0.1 -p "$port" && break
  sleep 1
done
pg_isready -q -h 127.0.0.1 -p "$port" || { say "the server does not answer on port $port"; exit 1; }

# psql as the postgres superuser (peer authentication on the local socket), from a folder
# that user can read
as_postgres() {
  if [ "$(id -u)" -eq 0 ]; then
    (cd / && runuser -u postgres -- "$@")
  else
    (cd / && sudo -n -u postgres -- "$@")
  fi
}
as_postgres psql -q -X -v ON_ERROR_STOP=1 -p "$port" -d postgres >&2 <<SQL
DO \$\$
BEGIN
  IF EXISTS (SELECT FROM pg_roles WHERE rolname = '$ROLE') THEN
    ALTER ROLE $ROLE LOGIN PASSWORD '$PASSWORD';
  ELSE
    CREATE ROLE $ROLE LOGIN PASSWORD '$PASSWORD';
  END IF;
END
\$\$;
SELECT 'CREATE DATABASE $DATABASE OWNER $ROLE'
WHERE NOT EXISTS (SELECT FROM pg_database WHERE datname = '$DATABASE') \gexec
SQL
say "ready: database $DATABASE on 127.0.0.1:$port"
echo "postgresql+psycopg://$ROLE:$PASSWORD@127.0.0.1:$port/$DATABASE"
