// Open an MCAP file with @mcap/core's *indexed* reader (summary, chunk and message
// indexes: the path Foxglove takes) and print one JSON object:
// {profile, library, channels: {topic: {schema, schemaEncoding, messageEncoding,
//  metadataKeys, statisticsCount, count}}, metadata: [names], chunks}
// "count" is what readMessages() yields per topic through the message indexes;
// "statisticsCount" is what the Statistics record claims. Exit 1 on any error.
import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import zstd from "@foxglove/wasm-zstd";
import lz4 from "@foxglove/wasm-lz4";
import { open } from "node:fs/promises";

const path = process.argv[2];
if (!path) {
  console.error("usage: node mcap_counts.mjs FILE.mcap");
  process.exit(2);
}
await zstd.isLoaded;
await lz4.isLoaded;
const handle = await open(path, "r");
try {
  const reader = await McapIndexedReader.Initialize({
    readable: new FileHandleReadable(handle),
    decompressHandlers: {
      zstd: (buf, size) => zstd.decompress(buf, Number(size)),
      lz4: (buf, size) => lz4(buf, Number(size)),
    },
  });
  const channels = {};
  for (const [id, ch] of reader.channelsById) {
    const schema = reader.schemasById.get(ch.schemaId);
    channels[ch.topic] = {
      schema: schema ? schema.name : "",
      schemaEncoding: schema ? schema.encoding : "",
      messageEncoding: ch.messageEncoding,
      metadataKeys: [...ch.metadata.keys()].sort(),
      statisticsCount: Number(reader.statistics?.channelMessageCounts.get(id) ?? -1),
      count: 0,
    };
  }
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    channels[reader.channelsById.get(msg.channelId).topic].count += 1;
  }
  const metadata = [];
  for await (const m of reader.readMetadata()) metadata.push(m.name);
  console.log(JSON.stringify({
    profile: reader.header.profile,
    library: reader.header.library,
    chunks: reader.chunkIndexes.length,
    channels,
    metadata,
  }));
} catch (err) {
  console.error(`error: ${path}: ${err.message ?? err}`);
  process.exitCode = 1;
} finally {
  await handle.close();
}
