// Connect to a Foxglove WebSocket server as the Foxglove app does and report what it got.
//
//   node connect.mjs URL [WAIT_S] [CA_PEM] [PUBLISH_JSON]
//
// The client is @foxglove/ws-protocol's FoxgloveClient over the `ws` package, asking for the
// subprotocol the foxglove-sdk server speaks (foxglove.sdk.v1). It subscribes to every channel
// advertised and counts the messages for WAIT_S seconds (default 2), then prints one JSON object:
// serverInfo, channels (topic, schemaName), messages per topic, the HTTP status of a refused
// upgrade, errors. CA_PEM: trust this CA for a wss:// URL ("" for none). PUBLISH_JSON: once the
// server is there, advertise /operator/cmd (json) and publish this text on it, as Foxglove's Publish
// panel does (out.published: true). Exit code 0 when serverInfo came, else 2.
import { readFileSync } from "node:fs";

import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol; // a CommonJS package

const [url, waitArg, caPath, publishJson] = process.argv.slice(2);
const waitS = Number(waitArg ?? 2);
const out = { serverInfo: null, channels: [], messages: {}, status: null, errors: [] };
const options = caPath ? { ca: readFileSync(caPath) } : {};
const ws = new WebSocket(url, ["foxglove.sdk.v1"], options);
ws.on("unexpected-response", (req, res) => {
  out.status = res.statusCode;
  req.destroy();
});
ws.on("error", (e) => out.errors.push(String(e)));
const client = new FoxgloveClient({ ws });
const topics = new Map();
client.on("error", (e) => out.errors.push(String(e)));
client.on("serverInfo", (info) => {
  out.serverInfo = { name: info.name, capabilities: info.capabilities };
  if (publishJson) {
    const ch = client.advertise({ topic: "/operator/cmd", encoding: "json", schemaName: "OperatorCmd" });
    setTimeout(() => {
      client.sendMessage(ch, new TextEncoder().encode(publishJson));
      out.published = true;
    }, 200);
  }
});
client.on("advertise", (channels) => {
  for (const ch of channels) {
    out.channels.push({ topic: ch.topic, schemaName: ch.schemaName });
    const id = client.subscribe(ch.id);
    topics.set(id, ch.topic);
  }
});
client.on("message", ({ subscriptionId }) => {
  const t = topics.get(subscriptionId);
  out.messages[t] = (out.messages[t] ?? 0) + 1;
});
setTimeout(() => {
  console.log(JSON.stringify(out));
  process.exit(out.serverInfo ? 0 : 2);
}, waitS * 1000);
