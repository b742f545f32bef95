#!/usr/bin/env bash
# POGEMA as the referee: replay a paths file of `d2m2n evaluate --horizon N --moves 4 --paths`
# on a `d2m2n generate pogema` scenario file in POGEMA 1.4.0 itself, step by step, and compare
# positions and metrics (POGEMA runs in its own environment: scripts/pogema-env.sh).
#
#     bash scripts/pogema-referee.sh PATHS.npz SCEN.npz HORIZON
set -euo pipefail
if [ "$#" -ne 3 ]; then
    echo "usage: bash scripts/pogema-referee.sh PATHS.npz SCEN.npz HORIZON" >&2
    exit 2
fi
here="$(cd "$(dirname "$0")" && pwd)"
python="$(bash "$here/pogema-env.sh")"
exec "$python" "$here/pogema_referee.py" "$@"
