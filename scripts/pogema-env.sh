#!/usr/bin/env bash
# The environment POGEMA 1.4.0 runs in (built once, in .pogema-env or $D2M2N_POGEMA_ENV): POGEMA
# pins old gymnasium / numpy / pydantic, so it never shares the project's. Prints its python.
#
#     bash scripts/pogema-env.sh
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
env="${D2M2N_POGEMA_ENV:-$here/../.pogema-env}"
mkdir -p "$(dirname "$env")"
exec 9>"$env.lock"
flock 9  # two runs at once (the test suite's workers) build it once
if [ ! -x "$env/bin/python" ] || ! "$env/bin/python" -c "import pogema" 2>/dev/null; then
    python3 -m venv "$env" >&2
    "$env/bin/pip" install --quiet "pogema==1.4.0" >&2
fi
flock -u 9
echo "$env/bin/python"
