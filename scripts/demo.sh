#!/usr/bin/env bash
# The README's main command: bootstrap (idempotent), then the live plant + observer demo.
# Extra arguments go to adhesion-demo (e.g. --scenario wet_recovery).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$((1 + $$ % 100))}"
bash scripts/bootstrap.sh
exec .venv/bin/adhesion-demo "$@"
