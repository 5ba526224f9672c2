#!/usr/bin/env bash
# Idempotent installer of the Rerun SDK used to read recordings back:
# $REPO/.venv-rerun with the pinned requirements.txt.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
source "$HERE/../pinned_venv.sh"
pinned_venv rerun/install "$REPO/.venv-rerun" "$HERE/requirements.txt" "${PYTHON:-python3}"
"$REPO/.venv-rerun/bin/python" -c "import rerun; print('[rerun/install] rerun-sdk', rerun.__version__)" >&2
