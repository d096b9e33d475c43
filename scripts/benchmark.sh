#!/usr/bin/env bash
# Benchmarks (not tests): `bash scripts/benchmark.sh accuracy`, `... performance`, `... campaign`,
# `... calibration` or `... survey`.
# Bootstraps like the other commands; DDS on loopback and a private domain unless set.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
source scripts/env.sh
bash scripts/bootstrap.sh
exec .venv/bin/adhesion-benchmark "$@"
