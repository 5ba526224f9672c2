"""Variant selection shared by the cross-check scripts.

install.sh writes $REPO/.venv/mitsuba_variant: line 1 the variant that
works on this machine (llvm_ad_rgb or scalar_rgb), line 2 the libLLVM path
for Dr.Jit (may be empty). MF_MITSUBA_VARIANT overrides the variant.
Must be called before `import mitsuba`.
"""
import os

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def setup_variant():
    variant, libllvm = "scalar_rgb", ""
    f = os.path.join(REPO, ".venv", "mitsuba_variant")
    if os.path.exists(f):
        lines = open(f).read().splitlines() + ["", ""]
        variant, libllvm = lines[0].strip() or variant, lines[1].strip()
    variant = os.environ.get("MF_MITSUBA_VARIANT", variant)
    if libllvm and "DRJIT_LIBLLVM_PATH" not in os.environ:
        os.environ["DRJIT_LIBLLVM_PATH"] = libllvm
    import mitsuba as mi
    mi.set_variant(variant)
    return variant
