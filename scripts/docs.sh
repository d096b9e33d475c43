#!/usr/bin/env bash
# The documentation site: Sphinx + MyST over README.md, docs/, results/ and CHANGELOG.rst,
# warnings as errors (every internal link and heading anchor checked). Output:
# build/docs/ (the start page is build/docs/docs/index.html).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh >/dev/null
exec .venv/bin/python -m sphinx -W --keep-going -q -b html -c docs . build/docs "$@"
