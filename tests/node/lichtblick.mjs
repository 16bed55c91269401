// The decoding path of Lichtblick (lichtblick-suite/lichtblick, packages/mcap-support), redone
// here with the same libraries at the versions it pins, so that a recording these functions
// cannot decode is one Lichtblick cannot show either:
//
// * decompressHandlers.ts: chunks are decompressed by @lichtblick/wasm-zstd's and
//   @lichtblick/wasm-lz4's `decompress(buffer, Number(decompressedSize))` (Lichtblick also
//   registers bz2, which hmas never writes, so it is left out and fails here); an uncompressed
//   chunk needs no handler.
// * parseChannel.ts: a channel with message encoding `protobuf` needs a schema with encoding
//   `protobuf`, and goes to parseProtobufSchema(schema.name, schema.data).
// * parseProtobufSchema.ts: `Root.fromDescriptor(bytes, { keepCase: true })` (protobufjs with
//   its descriptor extension), `resolveAll()`, `lookupType(name)`; google.protobuf.Timestamp and
//   Duration get a `toObject` that turns {seconds, nanos} into {sec, nsec} (and throws past
//   2^53 - 1 s); a message is `type.toObject(type.decode(bytes), { defaults: true, longs: BigInt })`.
// * protobufDefinitionsToDatatypes.ts: the message definitions the panels use, built from the
//   reflected type; it throws on repeated bytes and on a type that is not a protobuf scalar, and
//   parseProtobufSchema throws when the schema name is not among them.
//
// protobufjs has no `exports` map, so `protobufjs/ext/descriptor` (a directory) is loaded with
// require, as the bundler Lichtblick is built with resolves it.

import { createRequire } from "node:module";
import * as wasmZstd from "@lichtblick/wasm-zstd";
import decompressLZ4 from "@lichtblick/wasm-lz4";

const require = createRequire(import.meta.url);
/** @type {typeof import("protobufjs")} */
export const protobufjs = require("protobufjs");
// Installs Root.fromDescriptor and protobufjs.descriptor (FileDescriptorSet and friends).
require("protobufjs/ext/descriptor");

let handlersPromise;

/** Lichtblick's loadDecompressHandlers(), zstd and lz4. */
export async function loadDecompressHandlers() {
  return await (handlersPromise ??= (async () => {
    await Promise.all([wasmZstd.isLoaded, decompressLZ4.isLoaded]);
    return {
      zstd: (buffer, decompressedSize) =>
        new Uint8Array(wasmZstd.decompress(buffer, Number(decompressedSize))),
      lz4: (buffer, decompressedSize) =>
        new Uint8Array(decompressLZ4(buffer, Number(decompressedSize))),
    };
  })());
}

/** Lichtblick's parseChannel(), for the one message encoding an hmas recording uses. */
export function parseChannel(channel) {
  if (channel.messageEncoding === "protobuf") {
    if (channel.schema?.encoding !== "protobuf") {
      throw new Error(
        `Message encoding ${channel.messageEncoding} with ${
          channel.schema == undefined
            ? "no encoding"
            : `schema encoding '${channel.schema.encoding}'`
        } is not supported (expected protobuf)`,
      );
    }
    return parseProtobufSchema(channel.schema.name, channel.schema.data);
  }
  throw new Error(
    `Message encoding ${channel.messageEncoding} is not what an hmas recording uses (protobuf)`,
  );
}

export function stripLeadingDot(typeName) {
  return typeName.replace(/^\./, "");
}

/**
 * Lichtblick's parseProtobufSchema(): { datatypes, deserialize, rootType, root }. rootType and
 * root are extra (Lichtblick keeps them private) so the checker can look at the wire bytes too.
 */
export function parseProtobufSchema(schemaName, schemaData) {
  const root = protobufjs.Root.fromDescriptor(schemaData, { keepCase: true });
  root.resolveAll();
  const rootType = root.lookupType(schemaName);

  const fixTimeType = (type) => {
    if (!type || !(type instanceof protobufjs.Type)) {
      return;
    }
    type.setup();
    const prevToObject = type.toObject;
    type.toObject = (message, options) => {
      const result = prevToObject.call(type, message, options);
      const { seconds, nanos } = result;
      if (typeof seconds !== "bigint" || typeof nanos !== "number") {
        return result;
      }
      if (seconds > BigInt(Number.MAX_SAFE_INTEGER)) {
        throw new Error(
          `Timestamps with seconds greater than 2^53-1 are not supported (found seconds=${seconds}, nanos=${nanos})`,
        );
      }
      return { sec: Number(seconds), nsec: nanos };
    };
  };
  fixTimeType(root.lookup(".google.protobuf.Timestamp"));
  fixTimeType(root.lookup(".google.protobuf.Duration"));

  const deserialize = (data) =>
    rootType.toObject(
      rootType.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength)),
      { defaults: true, longs: BigInt },
    );

  const datatypes = new Map();
  protobufDefinitionsToDatatypes(datatypes, rootType);
  if (!datatypes.has(schemaName)) {
    throw new Error(
      `Protobuf schema does not contain an entry for '${schemaName}'. The schema name should be fully-qualified, e.g. '${stripLeadingDot(
        rootType.fullName,
      )}'.`,
    );
  }
  return { deserialize, datatypes, rootType, root };
}

function protobufScalarToRosPrimitive(type) {
  switch (type) {
    case "double":
      return "float64";
    case "float":
      return "float32";
    case "int32":
    case "sint32":
    case "sfixed32":
      return "int32";
    case "uint32":
    case "fixed32":
      return "uint32";
    case "int64":
    case "sint64":
    case "sfixed64":
      return "int64";
    case "uint64":
    case "fixed64":
      return "uint64";
    case "bool":
      return "bool";
    case "string":
      return "string";
  }
  throw new Error(`Expected protobuf scalar type, got ${type}`);
}

/** Lichtblick's protobufDefinitionsToDatatypes(). */
export function protobufDefinitionsToDatatypes(datatypes, type) {
  const definitions = [];
  datatypes.set(stripLeadingDot(type.fullName), { definitions });
  for (const field of type.fieldsArray) {
    if (field.resolvedType instanceof protobufjs.Enum) {
      for (const [name, value] of Object.entries(field.resolvedType.values)) {
        definitions.push({ name, type: "int32", isConstant: true, value });
      }
      definitions.push({ type: "int32", name: field.name });
    } else if (field.resolvedType) {
      const fullName = stripLeadingDot(field.resolvedType.fullName);
      definitions.push({ type: fullName, name: field.name, isComplex: true, isArray: field.repeated });
      if (!datatypes.has(fullName)) {
        protobufDefinitionsToDatatypes(datatypes, field.resolvedType);
      }
    } else if (field.type === "bytes") {
      if (field.repeated) {
        throw new Error("Repeated bytes are not currently supported");
      }
      definitions.push({ type: "uint8", name: field.name, isArray: true });
    } else if (
      type.fullName === ".google.protobuf.Timestamp" ||
      type.fullName === ".google.protobuf.Duration"
    ) {
      definitions.push({
        type: "int32",
        name: field.name === "seconds" ? "sec" : "nsec",
        isArray: field.repeated,
      });
    } else {
      definitions.push({
        type: protobufScalarToRosPrimitive(field.type),
        name: field.name,
        isArray: field.repeated,
      });
    }
  }
}
