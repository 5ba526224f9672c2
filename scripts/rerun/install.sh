#!/usr/bin/env bash
# Idempotent installer of the Rerun SDK used to read recordings back:
# $REPO/.venv-rerun (python3 -m venv) with the pinned requirements.txt.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/.venv-rerun"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
    echo "[rerun/install] creating $VENV" >&2
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$HERE/requirements.txt"
"$VENV/bin/python" -c "import rerun; print('[rerun/install] rerun-sdk', rerun.__version__)" >&2
