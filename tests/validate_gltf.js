// Validate a glTF file with the Khronos glTF validator; print its report as JSON.
// Usage: node validate_gltf.js FILE (run by the tests with NODE_PATH set to the install).
const fs = require("fs");
const validator = require("gltf-validator");

const path = process.argv[2];
const data = new Uint8Array(fs.readFileSync(path));
validator
  .validateBytes(data, {
    uri: path,
    maxIssues: 200,
    externalResourceFunction: (uri) => Promise.reject(new Error(`no external resources: ${uri}`)),
  })
  .then((report) => console.log(JSON.stringify(report)))
  .catch((error) => {
    console.error(`validation failed: ${error}`);
    process.exit(2);
  });
