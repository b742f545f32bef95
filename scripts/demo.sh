#!/usr/bin/env bash
# Sets everything up (./.venv) and runs the main job: `d2m2n demo` (extra arguments are passed on).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
exec "$root/.venv/bin/d2m2n" demo "$@"
