// Validates GLB files with the Khronos glTF validator (npm gltf-validator) and fails on any
// error. Usage: node scripts/gltf/validate.js FILE.glb [...]
// Prints each file's error / warning / info / hint counts and every message above hint level.
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

async function main() {
  const files = process.argv.slice(2);
  if (files.length === 0) {
    console.error("usage: node validate.js FILE.glb [...]");
    process.exit(2);
  }
  let failed = false;
  for (const file of files) {
    const bytes = new Uint8Array(fs.readFileSync(file));
    const report = await validator.validateBytes(bytes, {
      uri: path.basename(file),
      maxIssues: 1000,
    });
    const i = report.issues;
    console.log(
      `${file}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos, ` +
        `${i.numHints} hints (validator ${report.validatorVersion}; ` +
        `${report.info ? report.info.totalTriangleCount : "?"} triangles, ` +
        `${report.info ? report.info.materialCount : "?"} materials)`
    );
    for (const m of i.messages) {
      if (m.severity <= 2) {
        const level = ["error", "warning", "info"][m.severity];
        console.log(`  ${level} ${m.code} at ${m.pointer || m.offset}: ${m.message}`);
      }
    }
    if (i.numErrors > 0) failed = true;
  }
  process.exit(failed ? 1 : 0);
}

main().catch((e) => {
  console.error(`validation failed: ${e}`);
  process.exit(1);
});
