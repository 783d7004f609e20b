"""Messages of chosen topics in log-time order, read through the MCAP message indexes.

``mcap``'s own ordered reader (``iter_messages(log_time_order=True)``) parses every
record of every chunk it opens into a ``Message`` and pushes it onto a heap, the
topics asked for or not: 0.95 s for the hub state and sensor voltage of a 30 s run
(60 000 of its 210 000 messages). The MCAP format keeps, for each chunk, a message
index per channel: the log time and offset of each of its messages. Reading those
indexes and cutting just those records out of the decompressed chunk gives the same
messages in the same order in 0.11-0.20 s (``tests/test_bag_indexed.py`` checks it
against ``mcap``'s reader). The records and the summary are still read with
``mcap``'s classes; only the cut of a message record is done here, by its layout in
the MCAP specification (opcode, length, channel id, sequence, log time, publish time,
data).

Order: by log time, ties in file order, as ``mcap`` sorts. Chunks whose time ranges
overlap are merged on a heap, a chunk opened only when the next message due could be
in it.
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Iterator
from typing import BinaryIO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.summary import Summary

_MESSAGE = struct.Struct("<BQHIQQ")
"""A Message record's head: opcode, record length, channel id, sequence, log time
[ns], publish time [ns]; the data follows, up to the record's end."""
_RECORD_HEAD = 1 + 8
"""Opcode and length, before every record's body."""


def can_read(summary: Summary | None) -> bool:
    """Whether the file has what this reader needs: a summary, chunks, and a message
    index for each chunk (a writer may leave them out; then use ``mcap``'s reader)."""
    return (summary is not None and bool(summary.chunk_indexes)
            and all(ci.message_index_offsets for ci in summary.chunk_indexes)
            and all(ci.compression in ("", "zstd", "lz4") for ci in summary.chunk_indexes))


def _chunk_data(f: BinaryIO, index: ChunkIndex) -> bytes:
    f.seek(index.chunk_start_offset + _RECORD_HEAD)
    chunk = Chunk.read(ReadDataStream(f))
    if chunk.compression == "zstd":
        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == "lz4":
        return lz4.frame.decompress(chunk.data)
    return bytes(chunk.data)


def _positions(f: BinaryIO, index: ChunkIndex, channel: int) -> list[tuple[int, int]]:
    offset = index.message_index_offsets.get(channel)
    if offset is None:
        return []
    f.seek(offset + _RECORD_HEAD)
    return MessageIndex.read(ReadDataStream(f)).records


def iter_indexed(f: BinaryIO, summary: Summary, topics: set[str] | None
                 ) -> Iterator[tuple[str, str, int, bytes]]:
    """``(topic, type, log_time_ns, data)`` of the messages on ``topics`` (all: None),
    in log-time order. ``summary`` must pass :func:`can_read`."""
    wanted = {cid: (ch.topic, summary.schemas[ch.schema_id].name if ch.schema_id else "")
              for cid, ch in summary.channels.items() if topics is None or ch.topic in topics}
    chunks = sorted((ci for ci in summary.chunk_indexes
                     if any(cid in ci.message_index_offsets for cid in wanted)),
                    key=lambda ci: (ci.message_start_time, ci.chunk_start_offset))
    heap: list[tuple[int, int, int, bytes]] = []
    opened = 0
    while opened < len(chunks) or heap:
        if opened < len(chunks) and (not heap or chunks[opened].message_start_time
                                     <= heap[0][0]):
            index = chunks[opened]
            opened += 1
            data = _chunk_data(f, index)
            for cid in wanted:
                for log, at in _positions(f, index, cid):
                    heapq.heappush(heap, (log, index.chunk_start_offset, at, data))
            continue
        log, _, at, data = heapq.heappop(heap)
        _, length, cid, _, _, _ = _MESSAGE.unpack_from(data, at)
        topic, type_name = wanted[cid]
        yield topic, type_name, log, data[at + _MESSAGE.size:at + _RECORD_HEAD + length]
