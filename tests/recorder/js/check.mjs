// Independent reader check of MCAP files: not our code, the TypeScript reference reader.
//
//   node check.mjs FILE.mcap [...]
//
// For each file: stream every record with @mcap/core's McapStreamReader (validateCrcs: every chunk
// CRC), check the data-section CRC of the DataEnd record, open it again with McapIndexedReader over
// @mcap/nodejs's FileHandleReadable (summary CRC, chunk indexes, every message, chunk CRCs), and
// decode the first message of every channel with its schema: protobuf through
// @mcap/support's protobufFromBinaryDescriptor, jsonschema by JSON.parse plus the schema's
// required/type checks. Prints one JSON line per file; exits 1 on the first problem.
import { open, readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers, protobufFromBinaryDescriptor } from "@mcap/support";
import { crc32 } from "@foxglove/crc";

const decompressHandlers = await loadDecompressHandlers();

function jsonType(v) {
  if (v === null) return "null";
  if (Array.isArray(v)) return "array";
  if (Number.isInteger(v)) return "integer";
  return typeof v === "number" ? "number" : typeof v;
}

function typeOk(value, spec, defs) {
  if (!spec) return true;
  if (spec.$ref) return typeOk(value, defs[spec.$ref.split("/").pop()], defs);
  if (spec.anyOf) return spec.anyOf.some((s) => typeOk(value, s, defs));
  if (!spec.type) return true;
  const types = Array.isArray(spec.type) ? spec.type : [spec.type];
  const t = jsonType(value);
  return types.includes(t) || (t === "integer" && types.includes("number"));
}

function checkJson(obj, schema, where) {
  const defs = schema.$defs ?? {};
  for (const name of schema.required ?? []) {
    if (!(name in obj)) throw new Error(`${where}: required field ${name} missing`);
  }
  for (const [name, spec] of Object.entries(schema.properties ?? {})) {
    if (name in obj && !typeOk(obj[name], spec, defs)) {
      throw new Error(`${where}: field ${name} is ${jsonType(obj[name])}, schema says ${JSON.stringify(spec)}`);
    }
  }
}

async function checkFile(path) {
  const bytes = new Uint8Array(await readFile(path));
  // 1. stream every record, CRCs validated
  const stream = new McapStreamReader({ validateCrcs: true, decompressHandlers });
  stream.append(bytes);
  let streamed = 0;
  let dataEndOk = false;
  let offset = 8;
  for (let rec; (rec = stream.nextRecord()); ) {
    if (rec.type === "Message") streamed++;
    if (rec.type === "DataEnd") {
      dataEndOk = true;
      if (rec.dataSectionCrc !== 0) {
        // the DataEnd record sits right before the summary; find it from the footer
        const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
        const footer = bytes.byteLength - 8 - 29;
        const summaryStart = Number(view.getBigUint64(footer + 9, true));
        const dataEnd = (summaryStart || footer) - 13;
        offset = dataEnd;
        const crc = crc32(bytes.subarray(0, dataEnd));
        if (crc !== rec.dataSectionCrc) throw new Error(`${path}: data section CRC ${crc} != stored ${rec.dataSectionCrc}`);
      }
    }
  }
  if (!stream.done()) throw new Error(`${path}: stream reader did not reach the end (truncated?)`);
  if (!dataEndOk) throw new Error(`${path}: no DataEnd record`);

  // 2. indexed reading through the Node.js file handle
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle), decompressHandlers });
    const firstOf = new Map();
    let indexed = 0;
    let last = -1n;
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      indexed++;
      if (msg.logTime < last) throw new Error(`${path}: messages out of log-time order`);
      last = msg.logTime;
      if (!firstOf.has(msg.channelId)) firstOf.set(msg.channelId, msg);
    }
    if (indexed !== streamed) throw new Error(`${path}: indexed reader saw ${indexed} messages, stream reader ${streamed}`);
    const stats = reader.statistics;
    if (stats && Number(stats.messageCount) !== indexed) {
      throw new Error(`${path}: statistics say ${stats.messageCount} messages, read ${indexed}`);
    }
    // 3. decode one message of every channel with its schema
    const decoded = {};
    for (const [id, channel] of reader.channelsById) {
      const msg = firstOf.get(id);
      if (!msg) continue; // a channel with no messages has nothing to decode
      const schema = reader.schemasById.get(channel.schemaId);
      const where = `${path}: channel ${channel.topic}`;
      if (!schema) throw new Error(`${where}: no schema`);
      if (schema.encoding === "protobuf") {
        if (channel.messageEncoding !== "protobuf") throw new Error(`${where}: protobuf schema, ${channel.messageEncoding} messages`);
        const root = protobufFromBinaryDescriptor(schema.data);
        const type = root.lookupType(schema.name);
        const obj = type.toObject(type.decode(msg.data), { longs: String, bytes: Array });
        const err = type.verify(type.decode(msg.data));
        if (err) throw new Error(`${where}: ${err}`);
        if (schema.name === "foxglove.RawImage") {
          const need = obj.step * obj.height;
          if (obj.data.length !== need) throw new Error(`${where}: RawImage data ${obj.data.length} bytes, step*height ${need}`);
        }
        decoded[channel.topic] = { schema: schema.name, fields: Object.keys(obj).sort() };
      } else if (schema.encoding === "jsonschema") {
        if (channel.messageEncoding !== "json") throw new Error(`${where}: jsonschema schema, ${channel.messageEncoding} messages`);
        const js = JSON.parse(new TextDecoder().decode(schema.data));
        const obj = JSON.parse(new TextDecoder().decode(msg.data));
        checkJson(obj, js, where);
        decoded[channel.topic] = { schema: schema.name, fields: Object.keys(obj).sort() };
      } else {
        throw new Error(`${where}: schema encoding ${schema.encoding} not checked here`);
      }
    }
    console.log(JSON.stringify({ file: path, messages: indexed, channels: reader.channelsById.size, decoded }));
  } finally {
    await handle.close();
  }
}

try {
  for (const path of process.argv.slice(2)) await checkFile(path);
} catch (e) {
  console.error(String(e?.stack ?? e));
  process.exit(1);
}
