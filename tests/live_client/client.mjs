// The Foxglove WebSocket client of tests/test_live_view.py: the real @foxglove/ws-protocol client (the one the
// Foxglove app uses) against the foxglove node of `reactor-sim run --foxglove`. It decodes every message with
// the schema the server advertises (@foxglove/rosmsg parses the ros2msg text, @foxglove/rosmsg2-serialization
// reads the CDR), as the app does.
//
// node client.mjs URL SUBPROTOCOL NAMESPACE SAMPLES KP_GOOD KP_BAD
//   1. getParameters until /NAMESPACE/controller.kp is there; set kp = KP_GOOD, get it back; set kp = KP_BAD
//      (the refusal comes as an error status);
//   2. subscribe to every channel (the lockstep run starts once temperature is subscribed) and collect the
//      decoded temperature samples until SAMPLES stamps have come (a re-published sample arrives twice);
//   3. print one JSON document: server info, channels, parameters seen, statuses, the samples.
// A refused connection (e.g. the default subprotocol foxglove.websocket.v1) prints {"error": ...} and exits 3.
import rosmsg from "@foxglove/rosmsg";
import serialization from "@foxglove/rosmsg2-serialization";
import wsProtocol from "@foxglove/ws-protocol";
import net from "node:net";
import WebSocket from "ws";

const { parse } = rosmsg;
const { MessageReader } = serialization;
const { FoxgloveClient } = wsProtocol;

const [url, subprotocol, namespace, samples, kpGood, kpBad] = process.argv.slice(2);
const kp = `/${namespace}/controller.kp`;
const report = { serverInfo: null, channels: {}, parameters: {}, statuses: [], temperature: [], decoded: {} };
const readers = new Map();       // subscription id -> {topic, reader}
const stamps = new Set();        // the temperature samples' stamps seen
const waiting = new Map();       // request id -> resolve
const deadline = setTimeout(() => finish(4), 240_000);

// the server comes up with the foxglove node: wait for its port (at most 90 s)
const { hostname, port } = new URL(url);
for (let tries = 0; ; tries += 1) {
  const open = await new Promise((resolve) => {
    const socket = net.connect(Number(port), hostname, () => { socket.end(); resolve(true); });
    socket.on("error", () => resolve(false));
  });
  if (open) break;
  if (tries > 450) {
    console.log(JSON.stringify({ error: `nothing listens on ${url}` }));
    process.exit(3);
  }
  await new Promise((resolve) => setTimeout(resolve, 200));
}
const ws = new WebSocket(url, [subprotocol]);
ws.on("unexpected-response", (request, response) => {
  console.log(JSON.stringify({ error: `HTTP ${response.statusCode}` }));
  process.exit(3);
});
const client = new FoxgloveClient({ ws });

let finished = false;
function finish(code) {
  if (finished) return;
  finished = true;
  clearTimeout(deadline);
  client.close();
  // exit once the whole report is written (a pipe takes it in pieces; exit() at once would cut it)
  process.stdout.write(`${JSON.stringify(report)}\n`, () => process.exit(code));
}

function request(id, send) {
  return new Promise((resolve) => { waiting.set(id, resolve); send(); });
}

client.on("error", (error) => {
  console.log(JSON.stringify({ error: String(error?.message ?? error) }));
  process.exit(3);
});
client.on("close", () => finish(5));
client.on("serverInfo", (info) => { report.serverInfo = info; });
client.on("status", (status) => { report.statuses.push(status); });
client.on("parameterValues", (event) => {
  const resolve = waiting.get(event.id);
  waiting.delete(event.id);
  if (resolve) resolve(event.parameters);
});
client.on("advertise", (channels) => {
  for (const channel of channels) report.channels[channel.topic] = channel;
});
client.on("message", ({ subscriptionId, data }) => {
  const { topic, reader } = readers.get(subscriptionId);
  const message = reader.readMessage(data);
  report.decoded[topic] = (report.decoded[topic] ?? 0) + 1;
  if (topic === `/${namespace}/temperature`) {
    const { sec, nanosec } = message.header.stamp;
    const stamp = sec * 1e9 + nanosec;
    report.temperature.push([stamp, message.temperature]);
    stamps.add(stamp);       // a loaded lockstep loop re-publishes a sample: count each stamp once
    if (stamps.size >= Number(samples)) finish(0);
  }
});

client.on("open", async () => {
  let round = 0;
  for (;;) {
    const all = await request(`all-${round}`, () => client.getParameters([], `all-${round}`));
    round += 1;
    if (all.some((p) => p.name === kp)) {
      for (const p of all) report.parameters[p.name] = p.value;
      break;
    }
    await new Promise((resolve) => setTimeout(resolve, 200));
  }
  report.setGood = await request("set-good", () =>
    client.setParameters([{ name: kp, value: Number(kpGood), type: "float64" }], "set-good"));
  report.afterGood = await request("get-good", () => client.getParameters([kp], "get-good"));
  report.setBad = await request("set-bad", () =>
    client.setParameters([{ name: kp, value: Number(kpBad), type: "float64" }], "set-bad"));
  report.afterBad = await request("get-bad", () => client.getParameters([kp], "get-bad"));
  for (const channel of Object.values(report.channels)) {
    const definitions = parse(channel.schema, { ros2: true });
    readers.set(client.subscribe(channel.id), { topic: channel.topic, reader: new MessageReader(definitions) });
  }
});
