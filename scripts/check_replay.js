// Smoke check of a course run's browser view (`chase course run ... --out DIR` writes
// DIR/replay.html): runs the page's script with node against a stub DOM and canvas, drags
// the slider, plays the run to its end and prints the last status line; any exception in
// the page fails it. Usage: node scripts/check_replay.js DIR/replay.html
const fs = require("fs");
const html = fs.readFileSync(process.argv[2], "utf8");
const data = html.match(/<script type="application\/json" id="run">([\s\S]*?)<\/script>/)[1];
const code = html.match(/<script>\n([\s\S]*?)<\/script>/)[1];
const calls = { stroke: 0, fill: 0 };
function ctx() { return new Proxy({}, { get: (t, k) => (k in t ? t[k] : (k === "stroke" || k === "fill") ? () => calls[k]++ : () => {}), set: (t, k, v) => { t[k] = v; return true; } }); }
const els = {};
function el(id) { if (!els[id]) els[id] = { id, width: 1200, height: 360, value: "1", textContent: id === "run" ? data : "", getContext: () => ctx() }; return els[id]; }
const document = { getElementById: el };
let frames = [];
const requestAnimationFrame = f => frames.push(f);
new Function("document", "requestAnimationFrame", code)(document, requestAnimationFrame);
el("time").value = 500; el("time").oninput();
el("play").onclick({ target: el("play") });
for (let i = 0; i < 2000 && frames.length; i++) { const f = frames.shift(); f(i * 100); }
console.log("ok", calls, el("info").textContent.split("\n")[1]);
