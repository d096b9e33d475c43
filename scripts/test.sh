#!/usr/bin/env bash
# The README's test command: bootstrap (idempotent), lint, then the whole pytest suite.
# DDS stays on loopback and on a private domain unless the caller set these already.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
source scripts/env.sh
t0=$SECONDS
bash scripts/bootstrap.sh
echo "[test] bootstrap took $((SECONDS - t0)) s"
.venv/bin/ruff check adhesion_sensor adhesion_sim test launch setup.py
set +e
.venv/bin/python -m pytest "$@"
code=$?
set -e
if [ "$code" -eq 5 ]; then
  echo "[test] pytest collected no tests: failing" >&2
  exit 1
fi
exit "$code"
