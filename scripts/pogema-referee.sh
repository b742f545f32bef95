#!/usr/bin/env bash
# POGEMA as the referee: replay a paths file of `d2m2n evaluate --horizon N --moves 4 --paths`
# on a `d2m2n generate pogema` scenario file in POGEMA 1.4.0 itself, step by step, and compare
# positions and metrics. POGEMA pins old gymnasium / numpy / pydantic, so it runs in its own
# environment (built once, in .pogema-env or $D2M2N_POGEMA_ENV), never in the project's.
#
#     bash scripts/pogema-referee.sh PATHS.npz SCEN.npz HORIZON
set -euo pipefail
if [ "$#" -ne 3 ]; then
    echo "usage: bash scripts/pogema-referee.sh PATHS.npz SCEN.npz HORIZON" >&2
    exit 2
fi
here="$(cd "$(dirname "$0")" && pwd)"
env="${D2M2N_POGEMA_ENV:-$here/../.pogema-env}"
if [ ! -x "$env/bin/python" ] || ! "$env/bin/python" -c "import pogema" 2>/dev/null; then
    python3 -m venv "$env"
    "$env/bin/pip" install --quiet "pogema==1.4.0"
fi
exec "$env/bin/python" "$here/pogema_referee.py" "$@"
