#!/usr/bin/env node
// Validate glTF/GLB files with the Khronos glTF-Validator (npm package gltf-validator, installed
// by scripts/setup.sh into .tools/gltf-validator). Prints the validator's JSON report of each
// file on stdout (an array, one report per file); exit code 1 if any file has errors.
// Usage: node scripts/gltf_validate.js FILE.glb [FILE2.glb ...]
"use strict";
const fs = require("fs");
const path = require("path");

const here = path.resolve(__dirname, "..", ".tools", "gltf-validator", "node_modules", "gltf-validator");
let validator;
try {
  validator = require(process.env.GLTF_VALIDATOR_MODULE || here);
} catch (err) {
  console.error(`gltf_validate: cannot load the validator (${err.message}); run scripts/setup.sh`);
  process.exit(2);
}

async function main(files) {
  if (files.length === 0) {
    console.error("usage: node scripts/gltf_validate.js FILE.glb [...]");
    return 2;
  }
  const reports = [];
  let failed = false;
  for (const file of files) {
    const bytes = new Uint8Array(fs.readFileSync(file));
    const report = await validator.validateBytes(bytes, {
      uri: path.basename(file),
      maxIssues: 200,
      externalResourceFunction: (uri) => Promise.reject(`external resource ${uri} not allowed`),
    });
    report.file = file;
    reports.push(report);
    if (report.issues.numErrors > 0) failed = true;
  }
  process.stdout.write(JSON.stringify(reports, null, 1) + "\n");
  return failed ? 1 : 0;
}

main(process.argv.slice(2)).then((code) => process.exit(code), (err) => {
  console.error(`gltf_validate: ${err}`);
  process.exit(2);
});
