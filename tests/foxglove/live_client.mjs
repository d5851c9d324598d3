// Connects to a Foxglove WebSocket server (tinydt --live), subscribes to every advertised
// channel and exits 0 once it has received `need` messages on each of the topics asked for,
// printing one JSON line: the channels advertised (topic, encoding, schema name), the counts
// per topic and the first message of each topic asked for, decoded.
//
//   node live_client.mjs ws://127.0.0.1:8765 /tf,/dt/step [need=5] [timeout_s=30]
import wsProtocol from "@foxglove/ws-protocol";
const { FoxgloveClient } = wsProtocol;
import WebSocket from "ws";

const [url, topicsArg, needArg, timeoutArg] = process.argv.slice(2);
const topics = (topicsArg ?? "/tf,/dt/step").split(",");
const need = Number(needArg ?? 5);
const timeout = Number(timeoutArg ?? 30);

// The Foxglove SDK's server speaks the ws-protocol spec under its newer subprotocol name,
// `foxglove.sdk.v1` (the Foxglove app offers both); the client library's is the older name.
const client = new FoxgloveClient({
  ws: new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]),
});
const channels = new Map(); // subscription id -> channel
const advertised = [];
const counts = Object.fromEntries(topics.map((t) => [t, 0]));
const first = {};
const decoder = new TextDecoder();

client.on("advertise", (list) => {
  for (const ch of list) {
    advertised.push({ topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName, schemaEncoding: ch.schemaEncoding });
    const sub = client.subscribe(ch.id);
    channels.set(sub, ch);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const ch = channels.get(subscriptionId);
  if (!ch || !(ch.topic in counts)) return;
  counts[ch.topic] += 1;
  if (!(ch.topic in first)) {
    first[ch.topic] = JSON.parse(decoder.decode(data));
  }
  if (topics.every((t) => counts[t] >= need)) {
    console.log(JSON.stringify({ advertised, counts, first }));
    client.close();
    process.exit(0);
  }
});
client.on("error", (e) => {
  console.error(`live_client: ${e?.message ?? e}`);
});
setTimeout(() => {
  console.error(`live_client: timed out after ${timeout} s; counts ${JSON.stringify(counts)}`);
  process.exit(1);
}, timeout * 1000);
