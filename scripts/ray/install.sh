#!/usr/bin/env bash
# Idempotent installer of the Ray driver's Python environment:
# $REPO/.venv-ray with the pinned requirements.txt.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
source "$HERE/../pinned_venv.sh"
pinned_venv ray/install "$REPO/.venv-ray" "$HERE/requirements.txt" "${PYTHON:-python3}"
"$REPO/.venv-ray/bin/python" -c "import ray; print('[ray/install] ray', ray.__version__)" >&2
