#!/usr/bin/env bash
# Idempotent installer of the Ray driver's Python environment:
# $REPO/.venv-ray (python3 -m venv) with the pinned requirements.txt.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/.venv-ray"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
    echo "[ray/install] creating $VENV" >&2
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$HERE/requirements.txt"
"$VENV/bin/python" -c "import ray; print('[ray/install] ray', ray.__version__)" >&2
