#!/usr/bin/env bash
# Creates ./.venv and installs d2m2n with its test tools. Idempotent: a second run installs nothing
# unless pyproject.toml changed. Sourced by scripts/demo.sh and scripts/test.sh.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
py="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
  "$py" -m venv "$venv"
fi
stamp="$venv/.d2m2n-installed"
want="$(sha256sum "$root/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  # The pinned CPU build first: an unpinned torch would pull a multi-GB CUDA build. The package
  # metadata keeps torch>=2.2, which this pin satisfies, so the next step installs no other torch.
  "$venv/bin/python" -m pip install --quiet "torch==2.13.0"
  # dev: the test tools; cluster: Ray, which the sweep tests start as a 2-CPU local cluster
  "$venv/bin/python" -m pip install --quiet -e "$root[dev,cluster]"
  echo "$want" > "$stamp"
fi
