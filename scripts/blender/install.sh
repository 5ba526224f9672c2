#!/usr/bin/env bash
# Idempotent installer of Blender as a Python module (bpy from PyPI, pinned in
# requirements.txt) into $REPO/.venv-blender, for scripts/blender/check.py. bpy 4.2 needs
# Python 3.11: python3.11 when there is one, else python3 (checked).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/.venv-blender"
PY="${PYTHON:-$(command -v python3.11 || command -v python3)}"
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -c 'import sys; assert sys.version_info[:2] == (3, 11), f"bpy 4.2 needs Python 3.11, {sys.executable} is {sys.version.split()[0]}"'
    echo "[blender/install] creating $VENV with $PY" >&2
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$HERE/requirements.txt"
"$VENV/bin/python" -c "import bpy; print('[blender/install] bpy', bpy.app.version_string)" >&2
