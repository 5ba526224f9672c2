#!/usr/bin/env bash
# Idempotent installer for the NVIDIA FLIP reference (flip-evaluator on PyPI), used only
# to regenerate tests/fixtures/flip with scripts/flip/gen_fixtures.py. CI does not need it:
# the Rust tests read the committed fixtures.
#  - creates $REPO/.venv (python3 -m venv) if it is missing;
#  - installs the pinned scripts/flip/requirements.txt into it;
#  - checks that flip_evaluator imports and evaluates a tiny pair.
# Safe to run repeatedly.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/.venv"
PY="${PYTHON:-python3}"

log() { echo "[flip/install] $*" >&2; }

if [ ! -x "$VENV/bin/python" ]; then
    log "creating $VENV"
    "$PY" -m venv "$VENV"
fi
if ! "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$HERE/requirements.txt" >&2; then
    log "pip install failed"; exit 1
fi
"$VENV/bin/python" - >&2 <<'PYEOF'
import numpy as np
import flip_evaluator as fe
a = np.zeros((4, 4, 3), np.float32)
_, mean, params = fe.evaluate(a, a, "LDR", applyMagma=False)
assert mean == 0.0, mean
print("flip_evaluator OK, ppd", params["ppd"])
PYEOF
log "done: $VENV/bin/python scripts/flip/gen_fixtures.py regenerates tests/fixtures/flip"
