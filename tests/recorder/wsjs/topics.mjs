// What a Foxglove WebSocket server advertises, as @foxglove/ws-protocol's FoxgloveClient sees it:
//   node topics.mjs ws://127.0.0.1:PORT [SETTLE_S]
// Prints {serverInfo, channels: [{topic, encoding, schemaName, schema}]} once no new channel has come
// for SETTLE_S seconds (default 1) after the first.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol; // a CommonJS package
const [url, settleArg] = process.argv.slice(2);
const settleMs = Number(settleArg ?? 1) * 1000;
const out = { serverInfo: null, channels: [] };
const client = new FoxgloveClient({ ws: new WebSocket(url, ["foxglove.sdk.v1"]) }); // foxglove-sdk's name
let last = 0;
client.on("serverInfo", (info) => { out.serverInfo = info; });
client.on("advertise", (channels) => {
  for (const c of channels) out.channels.push({ topic: c.topic, encoding: c.encoding, schemaName: c.schemaName, schema: c.schema });
  last = Date.now();
});
client.on("error", (e) => { process.stderr.write(String(e) + "\n"); process.exit(1); });
const deadline = Date.now() + 20000;
const timer = setInterval(() => {
  if ((last && Date.now() - last > settleMs) || Date.now() > deadline) {
    clearInterval(timer);
    client.close();
    process.stdout.write(JSON.stringify(out) + "\n", () => process.exit(last ? 0 : 1));
  }
}, 50);
