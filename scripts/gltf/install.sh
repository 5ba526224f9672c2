#!/usr/bin/env bash
# Installs the Khronos glTF validator (npm gltf-validator, pinned in package.json) into
# scripts/gltf/node_modules, with the machine's Node.js and npm. Idempotent.
set -euo pipefail
cd "$(dirname "$0")"
if [ ! -d node_modules/gltf-validator ]; then
  npm install --no-audit --no-fund --loglevel=error
fi
node -e 'console.log("gltf-validator", require("gltf-validator/package.json").version)'
