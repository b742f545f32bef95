#!/usr/bin/env bash
# Sets everything up (./.venv) and runs the whole test suite (extra arguments go to pytest).
# Two pytest workers (pytest-xdist), one torch thread each (tests/conftest.py); `-n 0` after the
# command runs the suite in one process.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
cd "$root"
exec "$root/.venv/bin/python" -m pytest -n 2 "$@"
