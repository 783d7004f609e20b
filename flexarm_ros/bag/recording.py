"""A run's recording without ROS: which time a message is logged at, the writer, the
drain that ends it, and how a failure to write stops it.

A message's log time is its header stamp when it has one. An unstamped one (``Bool``,
``Float64``) gets, in lockstep, the latest sample time t_k seen on ``/clock``, the hub
state or the sensor voltage (the plant sends ``/clock`` after the sample's data), else
the wall clock, so a lockstep bag is indexed in simulated time.

With ``writer_process`` a helper process writes the MCAP and a callback only queues the
bytes (it pays when the recorder shares a busy executor and a core is idle: the
one-process layout). Not started (``wait_start``: a driver already running), nothing is
recorded. With the run's command key, a command without a valid signature is not
recorded, only counted (the plant refused it too), and a signed one is recorded without
its signature. A finish drains what still arrives
(no message for ``drain_s``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from flexarm_ros.bag.writer import BagWriter
from flexarm_ros.bag.writer_process import BagWriteError, BagWriterProcess
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.authority import DEFAULT_COMMANDERS, check_commanders, load_key, verify
from flexarm_ros.ros.cdr import cdr_stamp_ns, decode_received, encode_joint_state
from flexarm_ros.ros.diagnostics import Health
from flexarm_ros.ros.messages import MessageError

STAMPED = {"sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock"}
"""Types whose CDR payload starts with a builtin_interfaces/Time (after the 4-byte
encapsulation header): the Header's stamp, or Clock's clock."""
SAMPLE_TOPICS = {c.CLOCK_TOPIC.name, c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name}
COMMAND_TOPICS = {c.TORQUE_COMMAND.name, c.ACTUATOR_COMMAND.name}
"""The plant's (or a driver's) per-sample topics: their stamps are the sample time t_k
(the shaper's reference runs a sample ahead, and is not one of them)."""
COMPLETE_QUIET_S = 0.05
"""A lockstep drain's quiet time [s] once the bag is complete (:meth:`Recording.complete`:
every stamped topic has come up to the last sample), instead of ``drain_s``.

Every stamped topic of the contract comes once a sample (the plant's, the commands, the
reference, the estimates), so in lockstep the recorder can tell when the last sample's
messages are all in: what may still be on its way then is an unstamped message (the
``converged`` flag), which comes with the estimates. The recorder's default quiet time,
0.3 s, is for an estimator in another process that may still be working through its
queue; a complete bag no longer waits for it. A six-process ``flexarm run pd --duration
0.5`` took 1.71 s against 2.01 s (medians of six, taking turns, 2026-12-25), with the
same messages in the bag."""

POLL_S = 0.05
"""How often the recorder node calls :meth:`Recording.poll` [s]: hands its batch to the
helper process, and looks at its drain."""
DRAIN_POLL_S = 0.01
"""How often it does once a drain has begun (``~/finish``) [s]: the run is over, and
every look at :data:`POLL_S` added 25 ms on average to a run's end."""


class Recording:
    """Every topic of the contract into one bag.

    Parameters
    ----------
    directory
        The bag directory to create.
    chunk_bytes
        MCAP chunk size; a crash loses at most one chunk.
    lockstep
        Log unstamped messages at the latest sample time (else the wall clock).
    key_file, allowed
        The run's command key ('' : none) and the nodes whose signed commands are
        recorded (:mod:`flexarm_ros.ros.authority`).
    writer_process
        Write in a helper process (:class:`BagWriterProcess`), not in the caller.

    Raises
    ------
    BagWriteError, OSError
        When the bag cannot be created there.
    """

    def __init__(self, directory: Path, chunk_bytes: int, lockstep: bool,
                 writer_process: bool, key_file: str = "",
                 allowed: tuple[str, ...] = DEFAULT_COMMANDERS) -> None:
        self.writer: BagWriter | BagWriterProcess = (
            BagWriterProcess(directory, chunk_bytes) if writer_process
            else BagWriter(directory, chunk_bytes))
        for topic in c.TOPICS:
            self.writer.add_topic(topic)
        self.closed = False
        self.error: str | None = None
        """Why recording stopped early (the bag could not be written), or None."""
        self.draining = False
        self.last_message = time.monotonic()
        self._clock_ns: int | None = 0 if lockstep else None
        self.started = True
        """Record what arrives (False: drop it until the run starts)."""
        self.key = load_key(key_file) if key_file else None
        """With the run's command key, commands without a valid signature by a node of
        ``allowed`` are not recorded (the plant refused them), only counted in
        :attr:`unauthorized`."""
        self.allowed = check_commanders(allowed)
        self.unauthorized = 0
        self._min_lag_ns: int | None = None
        self._window: tuple[int, int] | None = None
        """With :meth:`open_window`: the stamps [ns, driver's clock] of the samples to keep
        (a recorder that runs behind does not keep what came before the start, and keeps
        what came before the end)."""
        self._wall_window: tuple[int, int] | None = None
        self._latest: dict[str, int] = {}
        """Per stamped topic, the latest stamp written [ns] (:meth:`complete`)."""

    def open_window(self, length_s: float = 0.0) -> None:
        """Record from now on: samples stamped from now, on the stamps' clock (a driver's,
        perhaps on another machine: taken as this clock minus the least delay seen), and
        unstamped messages arriving from now; with ``length_s`` > 0, only for that long
        [s] (a run of a set duration: what comes before ``~/finish`` reaches the
        recorder is not kept past it)."""
        now = time.time_ns()
        lag = self._min_lag_ns if self._min_lag_ns is not None else 0
        span = round(length_s * 1e9) if length_s > 0 else 2**62
        self._window, self._wall_window = (now - lag, now - lag + span), (now, now + span)
        self.started = True

    def close_window(self) -> None:
        """Keep nothing stamped after now (nor after the window's end); the backlog
        stamped before it is still kept (close with :meth:`drain`)."""
        now = time.time_ns()
        lag = self._min_lag_ns if self._min_lag_ns is not None else 0
        if self._window is not None and self._wall_window is not None:
            self._window = (self._window[0], min(self._window[1], now - lag))
            self._wall_window = (self._wall_window[0], min(self._wall_window[1], now))

    def recorder(self, topic: c.Topic) -> Callable[[bytes], None]:
        """The callback that records ``topic``'s serialised messages."""
        stamped = topic.type_name in STAMPED
        ticks = topic.name in SAMPLE_TOPICS
        name = topic.name
        command = name in COMMAND_TOPICS
        quiet = name == c.DIAGNOSTICS.name  # 1 Hz from every node: not what a drain waits for
        latest = self._latest

        def record(data: bytes) -> None:
            if ticks and self._window is None and not self.closed:
                lag = time.time_ns() - cdr_stamp_ns(data)  # the stamps' clock, against ours
                if self._min_lag_ns is None or lag < self._min_lag_ns:
                    self._min_lag_ns = lag
            if self.closed or not self.started:   # closed, failed, or not started yet
                return
            if command and self.key is not None:
                unsigned = self._verified(name, data)
                if unsigned is None:
                    self.unauthorized += 1
                    return
                data = unsigned
            if stamped:
                ns = cdr_stamp_ns(data)
                if ticks and self._clock_ns is not None and ns > self._clock_ns:
                    self._clock_ns = ns     # lockstep: the latest sample time seen
            else:
                ns = self._clock_ns if self._clock_ns is not None else time.time_ns()
            window = self._window if stamped else self._wall_window
            if window is not None and not window[0] <= ns <= window[1]:
                return                      # before the start or after the end
            if stamped:
                latest[name] = ns
            try:
                self.writer.write(name, data, ns)
            except (BagWriteError, OSError) as exc:
                self.fail(exc)
            if not quiet:
                self.last_message = time.monotonic()

        return record

    def _verified(self, topic: str, data: bytes) -> bytes | None:
        """The command without its signature if the signature is valid, else None (the
        signature authenticates the transport; the bag holds the command, and so does not
        depend on the run's key)."""
        assert self.key is not None
        try:
            m = decode_received(data)
        except MessageError:
            return None
        if len(m.effort) != 1 or not verify(self.key, topic, m.ns, m.effort[0], m.frame_id,
                                              self.allowed):
            return None
        return encode_joint_state(m.ns, m.name, m.position, m.velocity, m.effort)

    def finish(self, window: bool) -> None:
        """Close the window (``window``: a driver's run, :meth:`close_window`) and
        :meth:`drain`. A second call changes nothing: the orchestrator asks ``~/finish``
        again when an answer is lost."""
        if self.draining or self.closed:
            return
        if window:
            self.close_window()
        self.drain()

    def drain(self) -> None:
        """Close once nothing has arrived for a while (see :meth:`poll`)."""
        self.draining = True
        self.last_message = time.monotonic()

    def poll(self, drain_s: float) -> None:
        """Close a drain that has been quiet for ``drain_s`` (for :data:`COMPLETE_QUIET_S`
        once :meth:`complete`); else hand what arrived to the helper process (if any)."""
        if self.closed:
            return
        quiet = time.monotonic() - self.last_message
        if self.draining and (quiet >= drain_s
                              or (quiet >= COMPLETE_QUIET_S and self.complete())):
            self.close()
        elif isinstance(self.writer, BagWriterProcess):
            try:
                self.writer.flush()
            except BagWriteError as exc:
                self.fail(exc)

    def fail(self, exc: Exception) -> None:
        """The bag cannot be written: remember why once, and stop recording."""
        if self.error is None:
            self.error = f"recording stopped: {getattr(exc, 'strerror', None) or exc}"
        self.close()

    def close(self) -> None:
        """Close the bag (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self.writer.close()
        except (BagWriteError, OSError) as exc:
            self.fail(exc)

    def complete(self) -> bool:
        """In lockstep, whether every stamped topic recorded has come up to the latest
        sample time (the shaper's reference, which runs a sample ahead, beyond it): the
        last sample's messages are all in. False before the second sample, and outside
        lockstep (a driver's run has no last sample to wait for)."""
        clock = self._clock_ns
        if not clock:                       # None (not lockstep), or 0: no sample after t=0
            return False
        return all(ns > clock if name == c.REFERENCE.name else ns >= clock
                   for name, ns in self._latest.items())

    @property
    def sample_ns(self) -> int | None:
        """In lockstep, the latest sample time seen [ns]; else None."""
        return self._clock_ns

    def written(self) -> int:
        """Messages written so far."""
        return sum(self.counts().values())

    def health(self, last: dict[str, int]) -> Health:
        """The recorder's report on ``/diagnostics``: messages written, commands refused
        (a WARN while more are), and an ERROR once the bag could not be written."""
        h = Health({"messages": self.written(), "refused_commands": self.unauthorized,
                    "state": "closed" if self.closed else "recording" if self.started
                    else "waiting for ~/start"})
        if self.unauthorized > last.get("refused", 0):
            h.warnings.append(f"{self.unauthorized - last.get('refused', 0)} commands without "
                              "a valid signature since the last report: not recorded")
        last["refused"] = self.unauthorized
        if self.error:
            h.errors.append(self.error)
        return h

    def summary(self) -> str:
        """The recorder's closing line: the bag, its messages per topic, and the unsigned
        commands it refused."""
        refused = self.unauthorized
        return (f"closed {self.writer.directory} with {self.counts()}"
                + f"; {refused} unsigned commands not recorded" * (refused > 0))

    def counts(self) -> dict[str, int]:
        """Messages per topic that the writer took (topics with any)."""
        counts = (dict(self.writer.counts) if isinstance(self.writer, BagWriterProcess)
                  else {name: ch.count for name, ch in self.writer.channels.items()})
        return {name: n for name, n in counts.items() if n}
