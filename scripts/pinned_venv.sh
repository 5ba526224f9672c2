# Sourced by the tools' installers (scripts/*/install.sh): one function that makes a
# Python virtual environment and installs a pinned requirements file into it, idempotently.
#
#   pinned_venv TAG VENV REQUIREMENTS PYTHON [CHECK]
#
# creates VENV with PYTHON when it has no interpreter yet (running the Python snippet CHECK
# with PYTHON first, when given: a version requirement, say), then installs REQUIREMENTS.
# Messages go to stderr, prefixed with [TAG].
pinned_venv() {
    local tag="$1" venv="$2" req="$3" py="$4" check="${5:-}"
    if [ ! -x "$venv/bin/python" ]; then
        if [ -n "$check" ]; then
            "$py" -c "$check" || return 1
        fi
        echo "[$tag] creating $venv with $py" >&2
        "$py" -m venv "$venv" || return 1
    fi
    "$venv/bin/python" -m pip install -q --no-cache-dir --disable-pip-version-check -r "$req"
}
