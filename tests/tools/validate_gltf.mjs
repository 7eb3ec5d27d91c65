// Validates glTF 2.0 assets (.glb, or .gltf with external buffers) with the Khronos glTF
// Validator (npm `gltf-validator`, installed by setup.sh).
//
// Usage: node tests/tools/validate_gltf.mjs FILE...
// Prints one JSON line per file: {"file", "numErrors", "numWarnings", "numInfos", "numHints",
// "messages": [...], "report": <the validator's full report>}.
// Exit status: 0 when every file has 0 errors and 0 warnings, 1 otherwise (a file that cannot be
// read or whose format cannot be detected counts as failed), 2 on bad usage.
import { readFile } from "node:fs/promises";
import path from "node:path";
import validator from "gltf-validator";

const files = process.argv.slice(2);
if (files.length === 0) {
    console.error("usage: node validate_gltf.mjs FILE...");
    process.exit(2);
}

let failed = false;
for (const file of files) {
    const line = { file };
    try {
        const bytes = new Uint8Array(await readFile(file));
        const report = await validator.validateBytes(bytes, {
            uri: path.basename(file),
            maxIssues: 1000,
            externalResourceFunction: async (uri) =>
                new Uint8Array(await readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)))),
        });
        const issues = report.issues;
        Object.assign(line, {
            numErrors: issues.numErrors,
            numWarnings: issues.numWarnings,
            numInfos: issues.numInfos,
            numHints: issues.numHints,
            messages: issues.messages,
            report,
        });
        if (issues.numErrors > 0 || issues.numWarnings > 0) failed = true;
    } catch (e) {
        Object.assign(line, { numErrors: 1, numWarnings: 0, exception: String(e) });
        failed = true;
    }
    console.log(JSON.stringify(line));
}
process.exit(failed ? 1 : 0);
