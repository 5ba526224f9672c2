#!/usr/bin/env bash
# Background driver: renders the scenes of scripts/zoo/scenes.txt that are not committed yet,
# one after another (never two at once), each with `nice -n 19`, into out/zoo/NAME; then
# copies it to replay/zoo/NAME, regenerates replay/zoo/README.md and commits both (only those
# paths) on the current branch. scenes.txt is re-read before each scene, so its order can be
# changed while the driver runs; a scene that failed is not retried in the same run.
# Safe to restart: committed scenes are skipped.
#
#   setsid nohup bash scripts/zoo/render_all.sh > out/zoo/render_all.log 2>&1 < /dev/null &
set -uo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
cd "$REPO"
PY="$REPO/.venv/bin/python"
mkdir -p out/zoo replay/zoo

log() { echo "[render_all $(date +%H:%M:%S)] $*"; }

commit_paths() {   # commit_paths MESSAGE PATH...; retries while another git holds the index lock
    local msg="$1"; shift
    for _ in $(seq 1 30); do
        if git add -- "$@" && git commit -q -m "$msg" -- "$@"; then return 0; fi
        sleep 10
    done
    log "commit failed: $msg"; return 1
}

committed() { git ls-files --error-unmatch "replay/zoo/$1/truth/render_report.json" >/dev/null 2>&1; }

log "camera check"
nice -n 19 "$PY" scripts/zoo/zoo.py check-camera || { log "camera check FAILED: stopping"; exit 1; }

FAILED=" "
while true; do
    NEXT=""
    while read -r NAME ARGS; do
        case "$NAME" in ''|'#'*) continue ;; esac
        committed "$NAME" && continue
        case "$FAILED" in *" $NAME "*) continue ;; esac
        NEXT="$NAME $ARGS"; break
    done < scripts/zoo/scenes.txt
    [ -n "$NEXT" ] || break
    read -r NAME ARGS <<< "$NEXT"
    log "$NAME: rendering ($ARGS)"
    rm -rf "out/zoo/$NAME"
    # shellcheck disable=SC2086
    if ! nice -n 19 "$PY" scripts/zoo/zoo.py render $ARGS --out "out/zoo/$NAME" > "out/zoo/$NAME.log" 2>&1; then
        log "$NAME: render FAILED (see out/zoo/$NAME.log)"; FAILED="$FAILED$NAME "; continue
    fi
    if ! nice -n 19 "$PY" scripts/zoo/zoo.py check-scene "out/zoo/$NAME" > "out/zoo/$NAME.check.log" 2>&1; then
        log "$NAME: check-scene FAILED (see out/zoo/$NAME.check.log): not committed"; FAILED="$FAILED$NAME "; continue
    fi
    rm -rf "replay/zoo/$NAME"
    cp -r "out/zoo/$NAME" "replay/zoo/$NAME"
    # the recorded command names the committed folder, not the render folder
    "$PY" - "$NAME" <<'PYEOF'
import json, sys
name = sys.argv[1]
p = f"replay/zoo/{name}/scene.json"
d = json.load(open(p))
d["command"] = d["command"].replace(f"--out out/zoo/{name}", f"--out replay/zoo/{name}")
with open(p, "w") as f:
    json.dump(d, f, indent=1)
    f.write("\n")
PYEOF
    "$PY" scripts/zoo/zoo_readme.py > /dev/null
    SUMMARY="$("$PY" -c "import json; r=json.load(open('replay/zoo/$NAME/truth/render_report.json')); print(f\"{r['times_s']['total']/60:.1f} min, {r['bytes']['total']/1e6:.1f} MB, depth check {'passed' if r['depth_check']['passed'] else 'FAILED'}, check-scene passed\")")"
    commit_paths "zoo: $NAME rendered by Mitsuba 3 ($ARGS; $SUMMARY)" "replay/zoo/$NAME" replay/zoo/README.md \
        && log "$NAME: committed $(git rev-parse --short HEAD) ($SUMMARY)"
done
log "no scene left to render (failed this run:${FAILED})"
