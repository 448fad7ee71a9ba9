"""MCAP files of a recording: a writer with size limit and rotation, and a reader that
survives a file cut off by a crash.

Layout of one file: a Metadata record ``hitab-swarm`` (fleet, world, format, part) written
first and outside any chunk, then zstd chunks holding Schema, Channel and Message records,
each chunk followed by its message indexes; a complete file ends with the summary section
(statistics, chunk indexes, repeated schemas and channels). Channels are registered lazily
inside the chunk of their first message, so every chunk that made it to disk can be read
without the summary: a file killed mid-run is readable up to its last complete chunk.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from swarm_record.schemas import SCHEMA_ENCODING, schema_bytes

__all__ = [
    "FORMAT",
    "McapSink",
    "RecordedMessage",
    "RecordingFile",
    "RotatingSink",
    "SizeLimitReached",
    "read_recording",
    "recording_parts",
]

FORMAT = "hitab-swarm/recording/1"
"""Value of the ``format`` metadata field; readers refuse other recordings."""
PROFILE = "hitab-swarm"
MESSAGE_ENCODING = "json"


class SizeLimitReached(Exception):
    """The file reached ``--max-size`` and rotation is off: recording stops cleanly."""


class McapSink:
    """One MCAP file being written: schemas by name and channels by topic, registered lazily.

    Args:
        path: file to create (truncated if it exists).
        schemas: schema name -> JSON Schema document.
        metadata: string map written as the ``hitab-swarm`` metadata record.
        chunk_size: uncompressed bytes per chunk before it is closed (also closed on flush).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        schemas: Mapping[str, Mapping[str, Any]],
        metadata: Mapping[str, str],
        chunk_size: int = 1 << 20,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[bytes] = open(self.path, "wb")
        try:
            self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            self._writer.start(profile=PROFILE, library="hitab-swarm recorder")
            self._writer.add_metadata(PROFILE, {"format": FORMAT, **dict(metadata)})
            self._fh.flush()
        except BaseException:
            self._close_quietly()
            raise
        self._schema_docs = schemas
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.messages = 0
        self.closed = False
        self._final_size = 0

    def _channel(self, topic: str, schema: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema_ids.get(schema)
            if sid is None:
                doc = self._schema_docs[schema]
                sid = self._writer.register_schema(schema, SCHEMA_ENCODING, schema_bytes(doc))
                self._schema_ids[schema] = sid
            cid = self._writer.register_channel(topic, MESSAGE_ENCODING, sid, {"schema": schema})
            self._channels[topic] = cid
        return cid

    def write(
        self, topic: str, schema: str, data: bytes, log_time: int, publish_time: int | None = None
    ) -> None:
        """Add one message (JSON bytes) on ``topic``; times are ns since the Unix epoch."""
        cid = self._channel(topic, schema)
        self._writer.add_message(
            cid, log_time, data, log_time if publish_time is None else publish_time, self.messages
        )
        self.messages += 1

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS (a SIGKILL then loses nothing)."""
        self._writer.flush()

    @property
    def size(self) -> int:
        """Bytes written to the file so far (closed chunks only)."""
        return self._final_size if self.closed else self._fh.tell()

    def _close_quietly(self) -> None:
        try:
            self._fh.close()
        except OSError:
            pass  # the data that did not fit is reported by the write that failed

    def close(self) -> None:
        """Write the summary section and close the file."""
        if self.closed:
            return
        try:
            self._writer.finish()
            self._fh.flush()
        finally:
            self._final_size = self._fh.tell()
            self.closed = True
            self._close_quietly()


class RotatingSink:
    """Writes ``base`` (or ``base.000.mcap``, ``base.001.mcap``... when rotating).

    Args:
        base: the ``-o`` path.
        max_bytes: size of one file (0: unlimited).
        rotate: start a new file at ``max_bytes`` (else raise :class:`SizeLimitReached`).
        keep: with rotation, how many files to keep (older ones are deleted; 0 keeps all).
        on_new_file: called with each new :class:`McapSink` after the first (the recorder
            re-writes the latest hierarchy, library, roles and live tokens there, so every
            part replays on its own).
    """

    def __init__(
        self,
        base: str | Path,
        *,
        schemas: Mapping[str, Mapping[str, Any]],
        metadata: Mapping[str, str],
        max_bytes: int = 0,
        rotate: bool = False,
        keep: int = 0,
        chunk_size: int = 1 << 20,
        on_new_file: Callable[[McapSink], None] | None = None,
    ) -> None:
        self.base = Path(base)
        self.schemas, self.metadata = schemas, dict(metadata)
        self.max_bytes, self.rotate, self.keep = max_bytes, rotate, keep
        # a chunk is the unit a crash or the size limit can cut: keep it well under the limit
        self.chunk_size = (
            chunk_size if max_bytes <= 0 else max(4096, min(chunk_size, max_bytes // 8))
        )
        self.on_new_file = on_new_file
        self.part = 0
        self.paths: list[Path] = []
        self.bytes_done = 0  # bytes of the files already closed
        self.sink = self._open()

    def _path(self, part: int) -> Path:
        if not self.rotate:
            return self.base
        stem = self.base.name[:-5] if self.base.name.endswith(".mcap") else self.base.name
        return self.base.with_name(f"{stem}.{part:03d}.mcap")

    def _open(self) -> McapSink:
        path = self._path(self.part)
        sink = McapSink(
            path,
            schemas=self.schemas,
            chunk_size=self.chunk_size,
            metadata={**self.metadata, "part": str(self.part)},
        )
        self.paths.append(path)
        if self.rotate and self.keep > 0:
            while len(self.paths) > self.keep:
                old = self.paths.pop(0)
                old.unlink(missing_ok=True)
        return sink

    def write(
        self, topic: str, schema: str, data: bytes, log_time: int, publish_time: int | None = None
    ) -> None:
        """Add one message; rotates (or raises SizeLimitReached) when the file is full."""
        self.sink.write(topic, schema, data, log_time, publish_time)

    def flush(self) -> None:
        """Flush the current file, then apply the size limit."""
        self.sink.flush()
        self.check_size()

    def check_size(self) -> None:
        """Rotate or stop if the current file reached ``max_bytes``."""
        if self.max_bytes <= 0 or self.sink.size < self.max_bytes:
            return
        if not self.rotate:
            raise SizeLimitReached(f"{self.sink.path} reached {self.max_bytes / 2**20:g} MiB")
        self.bytes_done += self._close_current()
        self.part += 1
        self.sink = self._open()
        if self.on_new_file is not None:
            self.on_new_file(self.sink)

    def _close_current(self) -> int:
        self.sink.close()
        try:
            return os.path.getsize(self.sink.path)
        except OSError:
            return 0

    @property
    def size(self) -> int:
        """Bytes written over every part."""
        return self.bytes_done + self.sink.size

    def close(self) -> None:
        """Finish the current file."""
        self.sink.close()


# ---------------------------------------------------------------------------------------------
# reading


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One message of a recording: receive time (ns), key, schema name, JSON bytes."""

    log_time: int
    topic: str
    schema: str
    data: bytes
    publish_time: int = 0


@dataclass
class RecordingFile:
    """What :func:`read_recording` found in one file."""

    path: Path
    metadata: dict[str, str] = field(default_factory=dict)
    schemas: dict[str, bytes] = field(default_factory=dict)
    messages: list[RecordedMessage] = field(default_factory=list)
    complete: bool = False  # the footer was reached (not cut off)
    problem: str = ""  # why reading stopped early ("" if complete)

    @property
    def fleet(self) -> str:
        """The recorded fleet name ('' if unknown)."""
        return self.metadata.get("fleet", "")

    @property
    def world(self) -> str:
        """The recorded world name ('' if none)."""
        return self.metadata.get("world", "")

    def iter_topic(self, prefix: str) -> Iterator[RecordedMessage]:
        """Messages whose key starts with ``prefix``, in file order."""
        return (m for m in self.messages if m.topic.startswith(prefix))


def read_recording(path: str | Path, *, limit_bytes: int = 1 << 30) -> RecordingFile:
    """Read every message of one recording file, in file order.

    A file cut off by a crash is read up to its last complete chunk: ``complete`` is False and
    ``problem`` says where reading stopped. Raises McapError (a ValueError subclass is not
    guaranteed) only for a file that is not a hitab-swarm recording at all.
    """
    p = Path(path)
    out = RecordingFile(p)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(p, "rb") as fh:
        reader = StreamReader(fh, validate_crcs=True, record_size_limit=limit_bytes)
        records = reader.records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                out.complete = True
                break
            except Exception as exc:  # EndOfFile, CRC, zstd, struct: all mean "cut off"
                out.problem = f"stopped after {len(out.messages)} messages: {type(exc).__name__}"
                if not out.metadata and not out.messages:
                    raise McapError(f"{p}: not a readable MCAP recording ({exc!r})") from None
                break
            if isinstance(rec, Metadata) and rec.name == PROFILE:
                out.metadata = dict(rec.metadata)
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
                out.schemas[rec.name] = rec.data
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    continue  # a message before its channel: not ours to guess
                sc = schemas.get(ch.schema_id)
                out.messages.append(
                    RecordedMessage(
                        rec.log_time, ch.topic, sc.name if sc else "", rec.data, rec.publish_time
                    )
                )
    if out.metadata.get("format") != FORMAT:
        raise McapError(f"{p}: not a hitab-swarm recording (format {out.metadata.get('format')!r})")
    return out


def recording_parts(paths: list[str | Path]) -> list[Path]:
    """Expand directories to their ``*.mcap`` files (sorted); files stay as given."""
    out: list[Path] = []
    for x in paths:
        p = Path(x)
        if p.is_dir():
            out.extend(sorted(p.glob("*.mcap")))
        else:
            out.append(p)
    return out
