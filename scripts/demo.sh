#!/usr/bin/env bash
# The README's main command: bootstrap (idempotent), then the live plant + observer demo.
# Extra arguments go to adhesion-demo (e.g. --scenario wet_recovery).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
source scripts/env.sh
bash scripts/bootstrap.sh
exec .venv/bin/adhesion-demo "$@"
