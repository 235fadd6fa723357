// Drive a Foxglove WebSocket server that has the playbackControl capability, as the Foxglove app does:
// subscribe to every channel, play at a speed, pause, seek while paused, play again.
//
//   node drive.mjs ws://127.0.0.1:PORT SPEED PLAY_S SEEK_OFFSET_S [finish]
//
// With `finish`, it then asks to seek back to the start (a re-run refuses that) and plays at 100x until
// the server says the playback has ended.
// The client is @foxglove/ws-protocol's FoxgloveClient (over the `ws` package). Its 0.8.0 release has
// no playback control yet, so the two playback frames are encoded here, beside it, as the foxglove-sdk
// server that answers them decodes them (rust/foxglove/src/protocol in foxglove/foxglove-sdk):
//   client playbackControlRequest, opcode 0x03: u8 command (0 play, 1 pause), f32 speed, u8 had_seek,
//     u64 seek_time, u32 request_id length, request_id (UTF-8), little-endian;
//   server playbackState, opcode 0x05: u8 status (0 playing, 1 paused, 2 buffering, 3 ended),
//     u64 current_time, f32 speed, u8 did_seek, u32 request_id length, request_id.
// Prints one JSON object: the server info, the channels, every message (topic, log time, sha256 of the
// bytes, wall ms since the start), every time and playbackState message, and the phases' wall times.
import { createHash } from "node:crypto";

import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol; // a CommonJS package

const [url, speedArg, playArg, seekArg, finishArg] = process.argv.slice(2);
const speed = Number(speedArg ?? 2);
const playS = Number(playArg ?? 1);
const seekOffsetS = Number(seekArg ?? 10);

const t0 = performance.now();
const ms = () => performance.now() - t0;
const out = { serverInfo: null, channels: [], messages: [], times: [], states: [], statuses: [], phases: {}, errors: [] };

function encodeRequest(play, spd, seekNs, requestId) {
  const id = new TextEncoder().encode(requestId);
  const buf = new ArrayBuffer(19 + id.byteLength);
  const v = new DataView(buf);
  v.setUint8(0, 0x03);
  v.setUint8(1, play ? 0 : 1);
  v.setFloat32(2, spd, true);
  v.setUint8(6, seekNs === undefined ? 0 : 1);
  v.setBigUint64(7, seekNs ?? 0n, true);
  v.setUint32(15, id.byteLength, true);
  new Uint8Array(buf, 19).set(id);
  return buf;
}

function parseState(data) {
  const view = new DataView(data.buffer ?? data, data.byteOffset ?? 0, data.byteLength);
  const n = view.getUint32(15, true);
  return {
    status: ["Playing", "Paused", "Buffering", "Ended"][view.getUint8(1)],
    currentTime: view.getBigUint64(2, true).toString(),
    speed: view.getFloat32(10, true),
    didSeek: view.getUint8(14) === 1,
    requestId: new TextDecoder().decode(new Uint8Array(view.buffer, view.byteOffset + 19, n)),
    wallMs: ms(),
  };
}

const sleep = (s) => new Promise((r) => setTimeout(r, s * 1000));
// foxglove-sdk's server speaks the same protocol under the subprotocol name "foxglove.sdk.v1" (it
// refuses FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.websocket.v1", with a 400), as the app asks
const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
// the playbackState frames go to us; everything else to the FoxgloveClient, as before
const clientOnMessage = ws.onmessage;
ws.onmessage = (event) => {
  const d = event.data;
  if (d instanceof ArrayBuffer && d.byteLength >= 19 && new DataView(d).getUint8(0) === 0x05) {
    out.states.push(parseState(new Uint8Array(d)));
    return;
  }
  clientOnMessage(event);
};
const waitState = async (requestId, timeoutS = 5) => {
  const deadline = ms() + timeoutS * 1000;
  while (ms() < deadline) {
    const st = out.states.find((s) => s.requestId === requestId);
    if (st) return st;
    await sleep(0.01);
  }
  throw new Error(`no playbackState for request ${requestId} within ${timeoutS} s`);
};

const topics = new Map();
const ready = new Promise((resolve, reject) => {
  client.on("error", (e) => out.errors.push(String(e)));
  client.on("close", () => reject(new Error("connection closed")));
  client.on("serverInfo", (info) => { out.serverInfo = info; });
  client.on("advertise", (channels) => {
    for (const c of channels) {
      out.channels.push({ id: c.id, topic: c.topic, encoding: c.encoding, schemaName: c.schemaName });
      topics.set(client.subscribe(c.id), c.topic);
    }
    resolve();
  });
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  out.messages.push({
    topic: topics.get(subscriptionId),
    logTime: timestamp.toString(),
    sha256: createHash("sha256").update(bytes).digest("hex"),
    wallMs: ms(),
  });
});
client.on("status", (st) => out.statuses.push({ level: st.level, message: st.message, wallMs: ms() }));
client.on("time", ({ timestamp }) => out.times.push({ time: timestamp.toString(), wallMs: ms() }));

try {
  await ready;
  await sleep(0.3); // the subscriptions reach the server
  const start = BigInt(out.serverInfo.dataStartTime.sec) * 1000000000n + BigInt(out.serverInfo.dataStartTime.nsec);

  out.phases.play = { sentMs: ms() };
  ws.send(encodeRequest(true, speed, undefined, "play"));
  out.phases.play.stateMs = (await waitState("play")).wallMs;
  await sleep(playS);

  out.phases.pause = { sentMs: ms() };
  ws.send(encodeRequest(false, speed, undefined, "pause"));
  out.phases.pause.stateMs = (await waitState("pause")).wallMs;
  await sleep(0.6);

  const seekNs = start + BigInt(Math.round(seekOffsetS * 1e9));
  out.phases.seek = { sentMs: ms(), seekNs: seekNs.toString() };
  ws.send(encodeRequest(false, speed, seekNs, "seek"));
  out.phases.seek.stateMs = (await waitState("seek")).wallMs;
  await sleep(0.4);

  out.phases.play2 = { sentMs: ms() };
  ws.send(encodeRequest(true, 1.0, undefined, "play2"));
  out.phases.play2.stateMs = (await waitState("play2")).wallMs;
  await sleep(0.8);
  out.phases.end = { sentMs: ms() };
  if (finishArg === "finish") {
    out.phases.seekback = { sentMs: ms() };
    ws.send(encodeRequest(true, 1.0, start, "seekback"));
    out.phases.seekback.stateMs = (await waitState("seekback")).wallMs;
    ws.send(encodeRequest(true, 100.0, undefined, "finish"));
    const deadline = ms() + 30000;
    while (!out.states.some((s) => s.status === "Ended") && ms() < deadline) await sleep(0.05);
    if (!out.states.some((s) => s.status === "Ended")) throw new Error("the playback did not end within 30 s");
    out.phases.ended = { sentMs: ms() };
  }
} catch (e) {
  out.errors.push(String(e));
}
client.close();
// exit once the pipe has taken it all (a pipe holds 64 KiB; process.exit at once would cut it there)
process.stdout.write(JSON.stringify(out) + "\n", () => process.exit(out.errors.length ? 1 : 0));
