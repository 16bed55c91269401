"""Reading a recording whole and writing it again with the official Python MCAP writer.

The tests use it to copy a real `hmas` recording message for message (`read`, then `write`),
changing exactly one thing on the way, and to build protobuf message classes from the
FileDescriptorSets a file carries (`message_class`), without protoc or generated code.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.descriptor_pool import DescriptorPool
from google.protobuf.message_factory import GetMessageClass
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Header, Schema
from mcap.writer import CompressionType, Writer

# The metadata record hmas writes last, after every message.
CLOSING_METADATA = "hmas.run"


@dataclass
class Stored:
    """One message as stored: its channel's topic, its header and its body."""

    topic: str
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class Contents:
    """Everything of a recording a copy needs, as the official reader gives it."""

    header: Header
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    attachments: list[Attachment]
    metadata: list[tuple[str, dict[str, str]]]
    messages: list[Stored]
    _types: dict[str, Any] = field(default_factory=dict, repr=False)

    def channel(self, topic: str) -> Channel:
        return next(c for c in self.channels.values() if c.topic == topic)

    def schema(self, topic: str) -> Schema:
        return self.schemas[self.channel(topic).schema_id]

    def message_type(self, topic: str):
        """The protobuf message class of `topic`, built from the file's own schema."""
        if topic not in self._types:
            self._types[topic] = message_class(self.schema(topic))
        return self._types[topic]

    def decode(self, m: Stored):
        return self.message_type(m.topic).FromString(m.data)

    def meta(self, name: str) -> dict[str, str]:
        return next(dict(md) for n, md in self.metadata if n == name)

    def replace(self, **changes) -> "Contents":
        """A shallow copy with some parts replaced (messages, attachments, metadata, ...)."""
        return dataclasses.replace(self, **changes)


_POOLS: dict[bytes, DescriptorPool] = {}


def descriptor_pool(fds: bytes) -> DescriptorPool:
    """A DescriptorPool holding every file of a serialized FileDescriptorSet (one per set)."""
    pool = _POOLS.get(fds)
    if pool is None:
        pool = DescriptorPool()
        files = {fd.name: fd for fd in FileDescriptorSet.FromString(fds).file}

        def add(name: str) -> None:
            fd = files.pop(name, None)
            if fd is None:
                return
            for dep in fd.dependency:
                add(dep)
            pool.Add(fd)

        while files:
            add(next(iter(files)))
        _POOLS[fds] = pool
    return pool


def message_class(schema: Schema | tuple[str, bytes]):
    """The message class of a protobuf schema record (or a (name, FileDescriptorSet) pair)."""
    name, data = (schema.name, schema.data) if isinstance(schema, Schema) else schema
    return GetMessageClass(descriptor_pool(data).FindMessageTypeByName(name))


def read(path: str | Path) -> Contents:
    """A whole recording, messages in file order; the schemas and channels of its summary."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert summary is not None, f"{path} has no summary section"
        channels = dict(summary.channels)
        messages = [
            Stored(ch.topic, m.sequence, m.log_time, m.publish_time, m.data)
            for _s, ch, m in reader.iter_messages(log_time_order=False)
        ]
        return Contents(
            header=header,
            schemas=dict(summary.schemas),
            channels=channels,
            attachments=list(reader.iter_attachments()),
            metadata=[(m.name, dict(m.metadata)) for m in reader.iter_metadata()],
            messages=messages,
        )


def write(
    contents: Contents,
    dst: str | Path,
    *,
    compression: CompressionType = CompressionType.ZSTD,
    chunk_size: int = 1024 * 1024,
    use_chunking: bool = True,
) -> Path:
    """Write `contents` as an MCAP file with the official writer (valid CRCs, indexes and
    summary): header, attachments, the opening metadata, schemas and channels, then the
    messages with their own sequence and times, then the closing metadata `hmas.run`."""
    dst = Path(dst)
    with open(dst, "wb") as g:
        w = Writer(g, compression=compression, chunk_size=chunk_size, use_chunking=use_chunking)
        w.start(profile=contents.header.profile, library=contents.header.library)
        for a in contents.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for name, md in contents.metadata:
            if name != CLOSING_METADATA:
                w.add_metadata(name, md)
        schema_ids = {
            sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in sorted(contents.schemas.items())
        }
        channel_ids = {
            c.topic: w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata)
            for _cid, c in sorted(contents.channels.items())
        }
        for m in contents.messages:
            w.add_message(channel_ids[m.topic], m.log_time, m.data, m.publish_time, m.sequence)
        for name, md in contents.metadata:
            if name == CLOSING_METADATA:
                w.add_metadata(name, md)
        w.finish()
    return dst


def messages_of(path: str | Path, topics: Iterable[str] | None = None) -> list[tuple[str, int, int, int, bytes]]:
    """(topic, sequence, log_time, publish_time, data) of every message, in file order."""
    with open(path, "rb") as f:
        return [
            (ch.topic, m.sequence, m.log_time, m.publish_time, m.data)
            for _s, ch, m in make_reader(f).iter_messages(topics=topics, log_time_order=False)
        ]
