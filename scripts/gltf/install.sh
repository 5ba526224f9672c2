#!/usr/bin/env bash
# Installs the Khronos glTF validator (npm gltf-validator) and three.js (its GLTFLoader reads
# the export back in three_check.mjs), both pinned in package.json and package-lock.json,
# into scripts/gltf/node_modules with the machine's Node.js and npm. Idempotent.
set -euo pipefail
cd "$(dirname "$0")"
if [ ! -d node_modules/gltf-validator ] || [ ! -d node_modules/three ]; then
  npm ci --no-audit --no-fund --loglevel=error
fi
node -e 'const fs = require("fs"); for (const p of ["gltf-validator", "three"]) console.log(p, JSON.parse(fs.readFileSync("node_modules/" + p + "/package.json")).version)'
