// A page of our own that draws config/foxglove_layout.json's panels from a live foxglove node: NOT the Foxglove
// app (not reachable offline), but the same client library (@foxglove/ws-protocol's FoxgloveClient, the
// browser's WebSocket with subprotocol foxglove.sdk.v1) and the same decoding (the advertised ros2msg schemas
// through @foxglove/rosmsg and @foxglove/rosmsg2-serialization). Plots: each path's value against its
// message's header stamp; diagnostics: the latest status of each node; parameters: getParameters of the nodes.
// Bundled for the browser by tools/screenshot_live_view.sh (esbuild); opened as layout_page.html?url=ws://...
// The title becomes "rendered" once no sample has come for 2 s after the first one (the run is over).
// Parameters: fetched once the channels are advertised, again until the controller's are in.
import rosmsg from "@foxglove/rosmsg";
import serialization from "@foxglove/rosmsg2-serialization";
import { FoxgloveClient } from "@foxglove/ws-protocol";

import layout from "../../config/foxglove_layout.json";

const { parse } = rosmsg;
const { MessageReader } = serialization;
const COLORS = ["#4e79a7", "#e15759", "#59a14f", "#f28e2b", "#b07aa1", "#76b7b2"];
const LEVELS = ["OK", "WARN", "ERROR", "STALE"];
// the parameters the page lists (all of them are counted)
const SHOWN_PARAMETERS = /controller\.(controller_type|kp|ki|kd|alpha|beta|anti_windup)$|plant\.(h|end_time|lockstep)$/;

const url = new URLSearchParams(location.search).get("url") ?? "ws://127.0.0.1:8765";
const series = new Map();        // path -> [[t, value], ...]
const diagnostics = new Map();   // status name -> {level, message, stamp}
let parameters = [];
let lastMessage = 0;
let lastSample = 0;

// "/ns/topic.field[3]" -> {topic, fields: ["field", 3]}
function splitPath(path) {
  const dot = path.indexOf(".", path.lastIndexOf("/"));
  const fields = path.slice(dot + 1).split(/\.|\[(\d+)\]/).filter((f) => f !== undefined && f !== "");
  return { topic: path.slice(0, dot), fields: fields.map((f) => (/^\d+$/.test(f) ? Number(f) : f)) };
}
const plots = Object.entries(layout.configById).filter(([id]) => id.startsWith("Plot!"));
const wanted = new Map();        // topic -> [{path, fields}]
for (const [, config] of plots) {
  for (const { value } of config.paths) {
    const { topic, fields } = splitPath(value);
    if (!wanted.has(topic)) wanted.set(topic, []);
    wanted.get(topic).push({ path: value, fields });
    series.set(value, []);
  }
}

const readers = new Map();
let current = null;

// connect, and again every 500 ms until the foxglove node's server is up
function connect() {
  const attempt = new FoxgloveClient({ ws: new WebSocket(url, ["foxglove.sdk.v1"]) });
  attempt.on("close", () => { if (!lastMessage) setTimeout(connect, 500); });
  attempt.on("advertise", (channels) => {
    for (const channel of channels) {
      const reader = new MessageReader(parse(channel.schema, { ros2: true }));
      readers.set(attempt.subscribe(channel.id), { topic: channel.topic, reader });
    }
    attempt.getParameters([], "all");
  });
  attempt.on("parameterValues", (event) => { if (event.parameters.length) parameters = event.parameters; });
  current = attempt;
  attempt.on("message", ({ subscriptionId, data }) => {
    const { topic, reader } = readers.get(subscriptionId);
    const message = reader.readMessage(data);
    lastMessage = performance.now();
    if (topic === "/diagnostics") {      // each node's newest status by its stamp
      const stamp = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9;
      for (const status of message.status) {
        if (!(diagnostics.get(status.name)?.stamp > stamp)) diagnostics.set(status.name, { ...status, stamp });
      }
      return;
    }
    lastSample = performance.now();
    const stamp = message.header?.stamp ?? message.clock;
    const t = stamp.sec + stamp.nanosec * 1e-9;
    for (const { path, fields } of wanted.get(topic) ?? []) {
      const value = fields.reduce((v, f) => v?.[f], message);
      if (typeof value === "number") series.get(path).push([t, value]);
    }
  });
}
connect();

function drawPlot(canvas, config) {
  const context = canvas.getContext("2d");
  const { width, height } = canvas;
  const margin = { left: 56, right: 12, top: 26, bottom: 28 };
  context.fillStyle = "#fff";
  context.fillRect(0, 0, width, height);
  const lines = config.paths.map((p) => series.get(p.value));
  const points = lines.flat();
  context.fillStyle = "#222";
  context.font = "bold 14px sans-serif";
  context.fillText(config.title, margin.left, 17);
  if (!points.length) return;
  const [t0, t1] = [Math.min(...points.map((p) => p[0])), Math.max(...points.map((p) => p[0]))];
  let [y0, y1] = [Math.min(...points.map((p) => p[1])), Math.max(...points.map((p) => p[1]))];
  if (y1 - y0 < 1e-9) { y0 -= 1; y1 += 1; }
  const pad = 0.05 * (y1 - y0);
  [y0, y1] = [y0 - pad, y1 + pad];
  const x = (t) => margin.left + ((t - t0) / (t1 - t0 || 1)) * (width - margin.left - margin.right);
  const y = (v) => height - margin.bottom - ((v - y0) / (y1 - y0)) * (height - margin.top - margin.bottom);
  context.strokeStyle = "#ddd";
  context.font = "11px sans-serif";
  context.fillStyle = "#555";
  for (let i = 0; i <= 4; i += 1) {
    const v = y0 + ((y1 - y0) * i) / 4;
    context.beginPath();
    context.moveTo(margin.left, y(v));
    context.lineTo(width - margin.right, y(v));
    context.stroke();
    context.fillText(v.toPrecision(3), 4, y(v) + 4);
    const t = t0 + ((t1 - t0) * i) / 4;
    context.fillText(`${t.toFixed(0)} s`, x(t) - 12, height - 8);
  }
  lines.forEach((line, i) => {
    context.strokeStyle = COLORS[i % COLORS.length];
    context.lineWidth = 1.6;
    context.beginPath();
    line.forEach(([t, v], k) => (k ? context.lineTo(x(t), y(v)) : context.moveTo(x(t), y(v))));
    context.stroke();
    context.fillStyle = COLORS[i % COLORS.length];
    context.fillText(`${config.paths[i].label} (${line.length})`, width - margin.right - 150, margin.top + 14 * i + 8);
  });
}

function render() {
  for (const [id, config] of plots) drawPlot(document.getElementById(id), config);
  document.getElementById("diagnostics").innerHTML = [...diagnostics.values()]
    .sort((a, b) => a.name.localeCompare(b.name))
    .map((s) => `<tr class="level${s.level}"><td>${LEVELS[s.level] ?? s.level}</td><td>${s.name}</td>` +
      `<td>${s.message}</td></tr>`).join("");
  document.getElementById("parameters").innerHTML = parameters
    .filter((p) => SHOWN_PARAMETERS.test(p.name))
    .map((p) => `<tr><td>${p.name}</td><td>${JSON.stringify(p.value)}</td></tr>`).join("") +
    `<tr><td colspan="2">${parameters.length} parameters of the loop's nodes in all</td></tr>`;
  document.getElementById("status").textContent =
    `${url} — ${series.get(plots[0][1].paths[0].value).length} temperature samples`;
}

// the parameters of the loop's nodes, asked again until the controller's are there (the nodes start after the server)
setInterval(() => {
  if (current && !parameters.some((p) => p.name.endsWith("controller.kp"))) current.getParameters([], "again");
}, 2000);

setInterval(() => {
  render();
  if (lastSample && performance.now() - lastSample > 2000) document.title = "rendered";
}, 500);
