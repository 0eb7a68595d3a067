// Runs a Foxglove user script (TypeScript, as the layout ships it) on events, for tests/test_foxglove.py.
//
//   node run_script.js < {"source": "...", "events": [{"topic": "/t", "message": {...}}, ...]}
//
// Transpiles the source with TypeScript (type errors are not checked; a syntax error fails),
// calls its default export on each event in order, and prints {"inputs", "output", "results"}:
// one result per event (null where the script returned undefined).
"use strict";

const ts = require("typescript");

let text = "";
process.stdin.on("data", (chunk) => { text += chunk; });
process.stdin.on("end", () => {
  const { source, events } = JSON.parse(text);
  const compiled = ts.transpileModule(source, {
    compilerOptions: { module: ts.ModuleKind.CommonJS, target: ts.ScriptTarget.ES2020 },
    reportDiagnostics: true,
  });
  if (compiled.diagnostics && compiled.diagnostics.length) {
    const messages = compiled.diagnostics.map((d) => ts.flattenDiagnosticMessageText(d.messageText, "\n"));
    console.error(messages.join("\n"));
    process.exit(1);
  }
  const module = { exports: {} };
  new Function("module", "exports", "require", compiled.outputText)(module, module.exports, require);
  const script = module.exports.default;
  const results = events.map((event) => {
    const out = script(event);
    return out === undefined ? null : out;
  });
  process.stdout.write(JSON.stringify({ inputs: module.exports.inputs, output: module.exports.output, results }) + "\n");
});
