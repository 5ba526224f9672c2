#!/usr/bin/env bash
# Idempotent installer for the Mitsuba 3 cross-check.
#  - creates $REPO/.venv (python3 -m venv) and installs the pinned
#    scripts/mitsuba/requirements.txt into it;
#  - tries to install libllvm19 (Dr.Jit's LLVM backend needs LLVM >= 16;
#    with Debian's LLVM 15 the llvm_* variants abort);
#  - writes $REPO/.venv/mitsuba_variant with the variant that actually works
#    here: llvm_ad_rgb if it can render, otherwise scalar_rgb.
# Safe to run repeatedly; never fails just because apt is unavailable.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/.venv"
PY="${PYTHON:-python3}"

log() { echo "[mitsuba/install] $*" >&2; }

# 1. LLVM shared library for the vectorised llvm_* variants (best effort).
have_llvm_ge16() {
    ls /usr/lib/x86_64-linux-gnu/libLLVM-1[6-9]*.so* /usr/lib/x86_64-linux-gnu/libLLVM.so.1[6-9]* \
       /usr/lib/llvm-1[6-9]/lib/libLLVM*.so* /usr/lib/x86_64-linux-gnu/libLLVM-2[0-9]*.so* >/dev/null 2>&1
}
if [ -n "${MF_LIBLLVM+set}" ]; then
    log "MF_LIBLLVM set: skipping the LLVM install"
elif have_llvm_ge16; then
    log "LLVM >= 16 already present"
elif [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    log "installing libllvm19 via apt-get (best effort)"
    if ! (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends libllvm19) >&2; then
        log "apt-get failed; will fall back to scalar_rgb if the LLVM variant does not work"
    fi
else
    log "cannot apt-get (not root or no apt); LLVM variant may be unavailable"
fi

# 2. virtualenv + pinned packages.
if [ ! -x "$VENV/bin/python" ]; then
    log "creating $VENV"
    "$PY" -m venv "$VENV"
fi
if ! "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$HERE/requirements.txt" >&2; then
    log "pip install failed"; exit 1
fi

# 3. find the LLVM library for Dr.Jit and probe the variant in a subprocess
#    (an incompatible LLVM can abort the interpreter, so never in-process).
# MF_LIBLLVM (testing) forces a library; MF_LIBLLVM= (empty) forces scalar_rgb.
LIBLLVM="${MF_LIBLLVM-}"
[ -n "${MF_LIBLLVM+set}" ] || for f in /usr/lib/x86_64-linux-gnu/libLLVM-19.so* /usr/lib/x86_64-linux-gnu/libLLVM.so.19* \
         /usr/lib/llvm-19/lib/libLLVM*.so* /usr/lib/x86_64-linux-gnu/libLLVM-1[6-8].so* \
         /usr/lib/llvm-1[6-8]/lib/libLLVM*.so*; do
    if [ -e "$f" ]; then LIBLLVM="$f"; break; fi
done
VARIANT=scalar_rgb
if [ -n "$LIBLLVM" ]; then
    log "probing llvm_ad_rgb with DRJIT_LIBLLVM_PATH=$LIBLLVM"
    if DRJIT_LIBLLVM_PATH="$LIBLLVM" timeout 300 "$VENV/bin/python" - >&2 <<'PYEOF'
import mitsuba as mi
mi.set_variant("llvm_ad_rgb")
scene = mi.load_dict({"type": "scene", "integrator": {"type": "path"},
    "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 4, "height": 4}},
    "e": {"type": "constant"}, "s": {"type": "sphere"}})
img = mi.render(scene, spp=4)
import numpy as np
assert np.isfinite(np.array(img)).all()
print("llvm_ad_rgb OK")
PYEOF
    then VARIANT=llvm_ad_rgb; fi
fi
if [ "$VARIANT" = scalar_rgb ]; then
    log "llvm_ad_rgb not usable; checking scalar_rgb"
    "$VENV/bin/python" -c 'import mitsuba as mi; mi.set_variant("scalar_rgb"); print("scalar_rgb OK")' >&2
fi
[ "$VARIANT" = scalar_rgb ] && LIBLLVM=""
printf '%s\n%s\n' "$VARIANT" "$LIBLLVM" > "$VENV/mitsuba_variant"
log "variant: $VARIANT${LIBLLVM:+ (DRJIT_LIBLLVM_PATH=$LIBLLVM)}"
