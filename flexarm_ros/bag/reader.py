"""Read a run back from its bag into arrays (for reports, replay and checks).

JointState and Bool payloads go through the fast decoders of :mod:`flexarm_ros.ros.cdr`
(which read any publisher's CDR, not only ours); :func:`decode` gives the rosbags
type store for anything else. Times are the header stamps [s].
A bag recorded from hardware works too: entries it lacks (the tip, the
estimator) come back as NaN, and an empty topic as an empty array.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from numpy.typing import NDArray

from flexarm_ros.bag.indexed import can_read, iter_indexed
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import (
    JointStateData,
    decode_bool,
    decode_joint_state,
    decode_string,
    joint_state_layout,
)
from flexarm_ros.ros.messages import MessageError

Array = NDArray[np.float64]


class BagError(ValueError):
    """A bag cannot be read; the message names the file and the problem."""


@cache
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def mcap_path(bag: Path) -> Path:
    """The .mcap file of a bag directory (or the file itself)."""
    bag = Path(bag)
    if bag.is_file():
        return bag
    if not bag.is_dir():
        raise BagError(f"{bag}: no such bag directory or .mcap file")
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise BagError(f"{bag}: no .mcap file in the bag directory")
    return files[0]


def iter_raw(bag: Path, topics: set[str] | None = None, reverse: bool = False,
             ordered: bool = False) -> Iterator[tuple[str, str, int, bytes]]:
    """``(topic, type, log_time_ns, cdr bytes)`` of every message, in file order; with
    ``ordered``, in log-time order (the first message comes without reading the rest of
    the file); with ``reverse``, in reverse log-time order, from the end."""
    path = mcap_path(bag)
    with open(path, "rb") as f:
        sent = 0
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
            if ordered and not reverse and can_read(summary):
                stream: Iterator[tuple[str, str, int, bytes]] = iter_indexed(f, summary, topics)
            else:
                stream = ((channel.topic, schema.name, message.log_time, message.data)
                          for schema, channel, message in reader.iter_messages(
                              topics=list(topics) if topics else None,
                              log_time_order=ordered or reverse, reverse=reverse))
            for item in stream:
                yield item
                sent += 1
            return
        except Exception as exc:    # no summary (a crashed recorder): read in order
            if sent:                # ... but not again what already went out
                raise BagError(f"{path}: unreadable after {sent} messages ({exc})") from None
            f.seek(0)
        if reverse:
            yield from reversed(list(_walk_messages(f, topics)))
        else:
            yield from _walk_messages(f, topics)


def _walk_messages(f: BinaryIO, topics: set[str] | None
                   ) -> Iterator[tuple[str, str, int, bytes]]:
    """The messages of a damaged MCAP, record by record and chunk by chunk, up to the
    first truncated or corrupt record: what ``flexarm bag check`` counts as readable
    (:func:`flexarm_ros.bag.repair.check` walks the same way)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    try:
        for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            for r in breakup_chunk(record) if isinstance(record, Chunk) else [record]:
                if isinstance(r, Schema):
                    schemas.setdefault(r.id, r)
                elif isinstance(r, Channel):
                    channels.setdefault(r.id, r)
                elif isinstance(r, Message):
                    ch = channels[r.channel_id]
                    if topics is None or ch.topic in topics:
                        yield ch.topic, schemas[ch.schema_id].name, r.log_time, r.data
    except Exception:   # a truncated or corrupt record ends the readable part
        return


def decode(type_name: str, data: bytes) -> Any:
    """Deserialise CDR bytes of ``type_name`` with the rosbags type store."""
    return _typestore().deserialize_cdr(data, type_name)


@dataclass
class Series:
    """One JointState topic: stamps [s] and named values."""

    t: Array = field(default_factory=lambda: np.zeros(0))
    values: dict[str, Array] = field(default_factory=dict)

    def get(self, key: str) -> Array:
        """Values of ``entry/field`` (NaN where missing)."""
        return self.values.get(key, np.full(self.t.size, math.nan))


@dataclass(frozen=True)
class Report:
    """One node's status in a ``/diagnostics`` message."""

    t: float
    """Its stamp [s] (simulated time in lockstep)."""
    node: str
    level: int
    """0 OK, 1 WARN, 2 ERROR."""
    message: str
    values: dict[str, str]


def _reports(data: bytes) -> list[Report]:
    msg = decode(c.DIAGNOSTICS.type_name, data)
    t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    return [Report(t, s.name, int(s.level), s.message, {kv.key: kv.value for kv in s.values})
            for s in msg.status]


@dataclass
class RunData:
    """All contract topics of one bag as arrays."""

    path: Path
    series: dict[str, Series]
    counts: dict[str, int]
    converged_flags: list[bool]
    tuning: list[tuple[float, str]] = field(default_factory=list)
    """Live-tuning changes: (log time [s], 'NODE: NAME OLD -> NEW')."""
    diagnostics: list[Report] = field(default_factory=list)
    """The nodes' ``/diagnostics`` reports, in log-time order."""

    @property
    def t0(self) -> float:
        """Stamp of the first hub-state sample [s]."""
        s = self.series.get(c.HUB_STATE.name)
        return float(s.t[0]) if s is not None and s.t.size else 0.0


_FIELDS = {
    c.HUB_STATE.name: [(c.HUB_JOINT, "position"), (c.HUB_JOINT, "velocity"),
                       (c.HUB_JOINT, "effort"), (c.TIP_JOINT, "position"),
                       (c.TIP_JOINT, "velocity"), (c.HUB_TRUE, "position"),
                       (c.HUB_TRUE, "velocity")],
    c.PZT_SENSOR_TOPIC.name: [(c.PZT_SENSOR, "effort"), (c.PZT_SENSOR_TRUE, "effort"),
                              (c.PZT_ACTUATOR, "effort")],
    c.REFERENCE.name: [(c.HUB_JOINT, "position"), (c.HUB_JOINT, "velocity")],
    c.TORQUE_COMMAND.name: [(c.HUB_JOINT, "effort")],
    c.ACTUATOR_COMMAND.name: [(c.PZT_ACTUATOR, "effort")],
}


def _series(raw: list[bytes], wanted: list[tuple[str, str]] | None) -> Series:
    """Arrays of ``entry/field`` for one JointState topic (NaN where an entry is absent).

    When every message has the same length and names (the usual case, and always for
    this package's nodes) the doubles sit at the same offsets in each, and the whole
    topic is sliced at once with numpy; otherwise each message is decoded.
    """
    first = raw[0]
    names, fields = joint_state_layout(first)
    # same length, same frame_id and names, same three array lengths: same layout
    head = fields["position"][2] + 4
    counts = [at for _, _, at in fields.values()]
    uniform = all(len(d) == len(first) and d[12:head] == first[12:head]
                  and all(d[at:at + 4] == first[at:at + 4] for at in counts) for d in raw)
    keys = wanted if wanted is not None else [
        (n, f) for n in names for f in ("position", "velocity")]
    if uniform:
        table = np.frombuffer(b"".join(raw), dtype=np.uint8).reshape(len(raw), len(first))
        sec = table[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = table[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        t = (sec * 1_000_000_000 + nsec) * 1e-9
        values = {}
        for n, f in keys:
            off, count, _ = fields[f]
            if n in names and count == len(names):
                col = off + 8 * names.index(n)
                values[f"{n}/{f}"] = table[:, col:col + 8].copy().view("<f8")[:, 0]
            else:
                values[f"{n}/{f}"] = np.full(len(raw), math.nan)
        return Series(t, values)
    msgs = [decode_joint_state(d) for d in raw]
    t = np.array([m.ns for m in msgs], dtype=np.int64) * 1e-9
    values = {f"{n}/{f}": np.array([
        getattr(m, f)[m.name.index(n)] if n in m.name and len(getattr(m, f)) == len(m.name)
        else math.nan for m in msgs]) for n, f in keys}
    return Series(t, values)


def read_run(bag: Path) -> RunData:
    """Decode every contract topic of ``bag`` (but /clock) into :class:`RunData`."""
    raw: dict[str, list[bytes]] = {}
    counts: dict[str, int] = {}
    flags: list[bool] = []
    tuning: list[tuple[float, str]] = []
    reports: list[Report] = []
    wanted = {t.name for t in c.TOPICS if t.name != c.CLOCK_TOPIC.name}
    for topic, type_name, _log, data in iter_raw(bag, wanted):
        counts[topic] = counts.get(topic, 0) + 1
        if topic == c.CONVERGED.name:
            flags.append(decode_bool(data))
        elif topic == c.TUNING.name:
            try:
                tuning.append((_log * 1e-9, decode_string(data)))
            except MessageError as exc:
                raise BagError(f"{mcap_path(bag)}: {topic}: {exc}") from None
        elif topic == c.DIAGNOSTICS.name:
            try:
                reports += _reports(data)
            except Exception as exc:   # rosbags' deserialiser: any error is a bad message
                raise BagError(f"{mcap_path(bag)}: {topic}: malformed ({exc})") from None
        elif type_name == "sensor_msgs/msg/JointState":
            raw.setdefault(topic, []).append(data)
    if not counts:
        raise BagError(f"{mcap_path(bag)}: no readable messages")
    try:
        series = {topic: _series(items, None if topic == c.ESTIMATES.name
                                 else _FIELDS.get(topic, []))
                  for topic, items in raw.items()}
    except MessageError as exc:
        raise BagError(f"{mcap_path(bag)}: {exc}") from None
    return RunData(Path(bag), series, counts, flags, tuning, reports)


def estimator_outcome(run: RunData) -> tuple[list[float], float | None]:
    """Final frequency estimates [Hz] and the flag time [s] (None: never), from a bag."""
    est = run.series.get(c.ESTIMATES.name)
    if est is None or est.t.size == 0:
        return [], None
    modes = sorted(k for k in est.values if k.startswith("mode_") and k.endswith("/position"))
    final = [float(est.values[k][-1]) for k in modes]
    flag = est.get(f"{c.CONVERGED_ENTRY}/position")
    up = np.nonzero(flag >= 0.5)[0]
    return final, (float(est.t[up[0]] - run.t0) if up.size else None)


def indexed_topics(bag: Path) -> dict[str, tuple[str, int]] | None:
    """``topic -> (type, messages)`` from the MCAP summary, for topics with messages;
    None when the file has none (a crashed recorder's), where only reading the records
    in order can tell."""
    with open(mcap_path(bag), "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception:
            summary = None
        if summary is None or summary.statistics is None:
            return None
        counts = summary.statistics.channel_message_counts
        return {ch.topic: (summary.schemas[ch.schema_id].name, counts[cid])
                for cid, ch in summary.channels.items() if counts.get(cid)}


def message_counts(bag: Path) -> dict[str, int]:
    """Messages per topic, from the MCAP summary (or by reading, without one)."""
    if (known := indexed_topics(bag)) is not None:
        return {topic: n for topic, (_, n) in known.items()}
    counts: dict[str, int] = {}
    for topic, _, _, _ in iter_raw(bag):
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def hub_span_s(bag: Path, rate_hz: float) -> float:
    """From the first to the last hub-state stamp of a bag, plus one period [s] (0 without
    samples): the time a run recorded."""
    first, last = first_message(bag, c.HUB_STATE.name), first_message(bag, c.HUB_STATE.name,
                                                                      reverse=True)
    if first is None or last is None:
        return 0.0
    return (last[0] - first[0]) * 1e-9 + 1.0 / rate_hz


def first_message(bag: Path, topic: str, reverse: bool = False) -> tuple[int, bytes] | None:
    """``(log_time_ns, cdr bytes)`` of the first message of ``topic`` in log time (the
    last with ``reverse``), or None; it reads only the chunks it needs."""
    with contextlib.closing(iter_raw(bag, {topic}, reverse=reverse, ordered=True)) as stream:
        return next(((log, data) for _, _, log, data in stream), None)


def estimator_outcome_fast(bag: Path) -> tuple[list[float], float | None]:
    """:func:`estimator_outcome` for run summaries, reading the least it can: the
    estimates up to the first with the flag raised, the last one (from the end), and the
    first reference and hub state. The flag time counts from the shaper's first
    reference, the run's t = 0 and the time base of its slew (else from the first
    hub-state sample), as the loop's does, however late the estimator started."""
    def first(topic: str, reverse: bool = False) -> JointStateData | None:
        found = first_message(bag, topic, reverse)
        return decode_joint_state(found[1]) if found is not None else None

    last = first(c.ESTIMATES.name, reverse=True)
    if last is None:
        return [], None
    final = [p for n, p in zip(last.name, last.position, strict=False) if n.startswith("mode_")]
    flag_ns: int | None = None
    with contextlib.closing(iter_raw(bag, {c.ESTIMATES.name}, ordered=True)) as stream:
        for _, _, _, data in stream:
            msg = decode_joint_state(data)
            if dict(zip(msg.name, msg.position, strict=False)).get(c.CONVERGED_ENTRY,
                                                                    0.0) >= 0.5:
                flag_ns = msg.ns
                break
    if flag_ns is None:
        return final, None
    origin = first(c.REFERENCE.name)
    origin = origin if origin is not None else first(c.HUB_STATE.name)
    return final, (flag_ns - (origin.ns if origin is not None else flag_ns)) * 1e-9
