// A second MCAP implementation for the tests (issue 18): the TypeScript @mcap/core reads each recording
// given, protobufjs decodes the protobuf channels from the FileDescriptorSet in their schema (as Foxglove
// does), JSON channels are parsed. Prints one JSON object: per topic its encoding, schema, message count
// and decoding errors; the decoded waveform and envelope-spectrum messages in full.
//
//   node read_mcap.mjs FILE.mcap [FILE.mcap ...]
import { open } from "node:fs/promises";

import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";
import lz4 from "lz4js";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const decompressHandlers = {
  zstd: (data, size) => decompress(data, new Uint8Array(Number(size))),
  lz4: (data, size) => lz4.decompress(data, Number(size)),  // an LZ4 frame, as mcap writers store it
};

function fileReadable(handle, size) {
  return {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      await handle.read(buf, 0, Number(length), Number(offset));
      return buf;
    },
  };
}

// protobufjs built from a descriptor keeps the .proto field names (fs_hz, not fsHz).
const timeNs = (t) => (t ? BigInt(t.seconds ?? 0) * 1000000000n + BigInt(t.nanos ?? 0) : 0n);

const topics = {};
const waveforms = {};
const spectra = {};
for (const path of process.argv.slice(2)) {
  const handle = await open(path, "r");
  const { size } = await handle.stat();
  const reader = await McapIndexedReader.Initialize({ readable: fileReadable(handle, size), decompressHandlers });
  const types = new Map();
  for (const [id, schema] of reader.schemasById) {
    if (schema.encoding === "protobuf") {
      const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
      types.set(id, root.lookupType(schema.name));
    }
  }
  for await (const msg of reader.readMessages()) {
    const ch = reader.channelsById.get(msg.channelId);
    const schema = reader.schemasById.get(ch.schemaId);
    const t = (topics[ch.topic] ??= { encoding: ch.messageEncoding, schema: schema?.name ?? "", count: 0, errors: 0 });
    t.count += 1;
    try {
      if (ch.messageEncoding === "json") {
        JSON.parse(new TextDecoder().decode(msg.data));
      } else if (ch.messageEncoding === "protobuf") {
        const m = types.get(ch.schemaId).toObject(types.get(ch.schemaId).decode(msg.data), { longs: String });
        const log_time = msg.logTime.toString();
        if (schema.name === "bearing_monitor.Waveform") {
          (waveforms[ch.topic] ??= []).push({ log_time, t0_ns: timeNs(m.timestamp).toString(), fs_hz: m.fs_hz,
            seq: m.seq ?? "0", units: m.units, scale: m.scale ?? 0, samples: m.samples ?? [] });
        } else if (schema.name === "bearing_monitor.EnvelopeSpectrum") {
          (spectra[ch.topic] ??= []).push({ log_time, end_ns: timeNs(m.timestamp).toString(),
            points: (m.frequency_hz ?? []).length, top_hz: (m.frequency_hz ?? []).at(-1) ?? 0,
            amplitude_max: Math.max(...(m.amplitude ?? [0])), fault: m.fault ?? "", bpfo_hz: m.bpfo_hz ?? 0,
            bpfo_lines_hz: m.bpfo_lines_hz ?? [], shaft_hz: m.shaft_hz ?? 0 });
        }
      }
    } catch (err) {
      t.errors += 1;
    }
  }
  await handle.close();
}
process.stdout.write(JSON.stringify({ topics, waveforms, spectra }) + "\n");
