"""The message-index reader gives what ``mcap``'s own ordered reader gives.

The bags are written with ``mcap``'s Writer (not the project's): small chunks, log
times out of file order so that chunks overlap in time, ties between topics, each
compression, and files without message indexes (where the project falls back to
``mcap``'s reader). The truth is ``mcap``'s ``iter_messages(log_time_order=True)``.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from flexarm_ros.bag.indexed import can_read
from flexarm_ros.bag.reader import first_message, iter_raw

TOPICS = ("/a", "/b", "/c")


def _write(path: Path, compression: CompressionType, index: IndexType,
           n: int = 3000, seed: int = 4) -> None:
    rng = random.Random(seed)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2048, compression=compression, index_types=index)
        w.start()
        schema = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        channels = [w.register_channel(t, "cdr", schema) for t in TOPICS]
        for k in range(n):
            log = max(0, k * 1000 + rng.choice((0, 0, 0, -150_000, 40_000)))  # late, early
            for ch in rng.sample(channels, rng.randint(1, 3)):
                w.add_message(ch, log_time=log, data=f"{ch}:{k}".encode(), publish_time=log)
        w.finish()


def _truth(path: Path, topics: set[str] | None) -> list[tuple[str, str, int, bytes]]:
    with open(path, "rb") as f:
        return [(ch.topic, s.name, m.log_time, m.data) for s, ch, m in
                make_reader(f).iter_messages(topics=topics, log_time_order=True)]


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4,
                                         CompressionType.NONE], ids=["zstd", "lz4", "none"])
@pytest.mark.parametrize("topics", [None, {"/b"}, {"/a", "/c"}], ids=["all", "one", "two"])
def test_the_indexed_read_equals_mcaps_ordered_read(tmp_path: Path, compression:
                                                    CompressionType, topics: set[str] | None
                                                    ) -> None:
    path = tmp_path / "x.mcap"
    _write(path, compression, IndexType.ALL)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert can_read(summary)
    starts = [ci.message_start_time for ci in summary.chunk_indexes]
    ends = [ci.message_end_time for ci in summary.chunk_indexes]
    assert any(b < a for a, b in zip(ends[:-1], starts[1:], strict=True)), "chunks overlap"
    want = _truth(path, topics)
    got = list(iter_raw(path, topics, ordered=True))
    assert len(want) > 1000
    assert got == want
    assert [m[2] for m in got] == sorted(m[2] for m in got)


def test_without_message_indexes_the_library_reads(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    _write(path, CompressionType.ZSTD, IndexType.CHUNK)     # chunk indexes only
    with open(path, "rb") as f:
        assert not can_read(make_reader(f).get_summary())
    assert list(iter_raw(path, {"/a"}, ordered=True)) == _truth(path, {"/a"})


def test_the_first_message_of_a_topic(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    _write(path, CompressionType.ZSTD, IndexType.ALL)
    for topic in TOPICS:
        first = _truth(path, {topic})[0]
        assert first_message(path, topic) == (first[2], first[3])
    assert first_message(path, "/none") is None
