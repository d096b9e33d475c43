#!/usr/bin/env bash
# Benchmarks (not tests): `bash scripts/benchmark.sh accuracy` or `... performance`.
# Bootstraps like the other commands; DDS on loopback and a private domain unless set.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$((1 + $$ % 100))}"
bash scripts/bootstrap.sh
exec .venv/bin/adhesion-benchmark "$@"
