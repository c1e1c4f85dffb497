// Headless Chromium (started with --remote-debugging-port=PORT) opens PAGE_URL; once the page's title is
// "rendered" (at most TIMEOUT_S), a PNG of the page is written to OUT.  node screenshot.mjs PORT PAGE_URL OUT TIMEOUT_S
import { writeFileSync } from "node:fs";
import WebSocket from "ws";

const [port, pageUrl, out, timeoutS] = process.argv.slice(2);
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));
let targets = null;
for (let tries = 0; !targets; tries += 1) {
  try {
    targets = await (await fetch(`http://127.0.0.1:${port}/json/list`)).json();
  } catch (error) {
    if (tries > 100) throw error;
    await sleep(200);
  }
}
const page = targets.find((t) => t.type === "page");
const ws = new WebSocket(page.webSocketDebuggerUrl);
await new Promise((resolve) => ws.on("open", resolve));
let next = 0;
const pending = new Map();
ws.on("message", (data) => {
  const reply = JSON.parse(data);
  if (pending.has(reply.id)) { pending.get(reply.id)(reply.result); pending.delete(reply.id); }
});
const send = (method, params = {}) => new Promise((resolve) => {
  next += 1;
  pending.set(next, resolve);
  ws.send(JSON.stringify({ id: next, method, params }));
});
await send("Page.enable");
await send("Emulation.setDeviceMetricsOverride", { width: 1400, height: 790, deviceScaleFactor: 1, mobile: false });
await send("Page.navigate", { url: pageUrl });
const deadline = Date.now() + Number(timeoutS) * 1000;
let title = "";
while (Date.now() < deadline) {
  title = (await send("Runtime.evaluate", { expression: "document.title" })).result.value;
  if (title === "rendered") break;
  await sleep(500);
}
const shot = await send("Page.captureScreenshot", { format: "png" });
writeFileSync(out, Buffer.from(shot.data, "base64"));
console.log(`written: ${out} (page title: ${title})`);
ws.close();
process.exit(title === "rendered" ? 0 : 1);
