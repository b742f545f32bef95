#!/usr/bin/env bash
# POGEMA's own partially observed baseline, BatchAStarAgent (A* on the map each agent has seen,
# from POGEMA's authors), on the episodes of a `d2m2n generate pogema` scenario file, in POGEMA
# 1.4.0 (its own environment: scripts/pogema-env.sh); writes POGEMA's metrics as JSON.
#
#     bash scripts/pogema-astar.sh SCEN.npz HORIZON RADIUS OUT.json
set -euo pipefail
if [ "$#" -ne 4 ]; then
    echo "usage: bash scripts/pogema-astar.sh SCEN.npz HORIZON RADIUS OUT.json" >&2
    exit 2
fi
here="$(cd "$(dirname "$0")" && pwd)"
python="$(bash "$here/pogema-env.sh")"
exec "$python" "$here/pogema_astar.py" "$@"
