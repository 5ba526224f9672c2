#!/usr/bin/env bash
# Takes the README's screenshot of the Rerun live view (docs/images/rerun_view.png):
# the sample replayed with --rerun, the recording served by the Rerun CLI's web viewer in
# the layout of scripts/rerun/blueprint.py, captured by headless Chromium (software WebGL)
# through playwright-core. Installs what it needs: the feature build, .venv-rerun, Debian's
# chromium (when root with apt), the pinned playwright-core.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
OUT="${1:-$REPO/docs/images/rerun_view.png}"
WORK="$REPO/target/rerun_screenshot"
cd "$REPO"
cargo build --release --features rerun
bash scripts/rerun/install.sh
command -v chromium >/dev/null || { [ "$(id -u)" = 0 ] && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; }
(cd "$HERE/screenshot" && npm install --no-audit --no-fund -q)
rm -rf "$WORK" && mkdir -p "$WORK"
./target/release/matfusion replay replay/sample_room --out "$WORK" --rerun "$WORK/view.rrd"
.venv-rerun/bin/python scripts/rerun/blueprint.py "$WORK/view.rrd" "$WORK/matfusion.rbl"
.venv-rerun/bin/rerun --serve-web "$WORK/view.rrd" "$WORK/matfusion.rbl" > "$WORK/serve.log" 2>&1 &
SERVER=$!
trap 'kill $SERVER 2>/dev/null || true' EXIT
sleep 3
node "$HERE/screenshot/shot.js" "http://127.0.0.1:9090?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy" "$OUT" 45
echo "wrote $OUT"
