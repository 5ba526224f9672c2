#!/usr/bin/env bash
# Idempotent installer of Blender as a Python module (bpy from PyPI, pinned in
# requirements.txt) into $REPO/.venv-blender, for scripts/blender/check.py. bpy 4.2 needs
# Python 3.11: python3.11 when there is one, else python3 (checked).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
source "$HERE/../pinned_venv.sh"
pinned_venv blender/install "$REPO/.venv-blender" "$HERE/requirements.txt" \
    "${PYTHON:-$(command -v python3.11 || command -v python3)}" \
    'import sys; assert sys.version_info[:2] == (3, 11), f"bpy 4.2 needs Python 3.11, {sys.executable} is {sys.version.split()[0]}"'
"$REPO/.venv-blender/bin/python" -c "import bpy; print('[blender/install] bpy', bpy.app.version_string)" >&2
