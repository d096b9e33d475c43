#!/usr/bin/env bash
# The README's test command: bootstrap (idempotent), lint, then the whole pytest suite
# (the documentation site's build among it). `--fast`: every test except those that start DDS
# nodes or other processes, the campaign and the numeric checks of several seconds each
# (pytest markers `ros`, `campaign`, `slow`), for the edit-test loop; other arguments go to
# pytest.
# DDS stays on loopback and on a private domain unless the caller set these already.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
source scripts/env.sh
t0=$SECONDS
bash scripts/bootstrap.sh
echo "[test] bootstrap took $((SECONDS - t0)) s"
.venv/bin/ruff check adhesion_sensor adhesion_sim test launch setup.py
markers=()
if [ "${1:-}" = "--fast" ]; then
  shift
  markers=(-m "not ros and not campaign and not slow")
fi
set +e
.venv/bin/python -m pytest "${markers[@]}" "$@"
code=$?
set -e
if [ "$code" -eq 5 ]; then
  echo "[test] pytest collected no tests: failing" >&2
  exit 1
fi
exit "$code"
