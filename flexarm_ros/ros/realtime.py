"""A node process's scheduling: ``SCHED_FIFO``, ``mlockall``, CPU affinity and a CPU
wake-up latency (:mod:`flexarm_ros.ros.cpu_latency`) for realtime, ``SCHED_BATCH`` for a
lockstep plant's readers, where the machine allows them.

``SCHED_BATCH`` (``batch``): a thread of this process that a message wakes does not
preempt the thread running on that CPU, and waits for it to block or use up its slice.
A process that inherited ``SCHED_FIFO`` (``chrt -f N``) keeps it.
In a lockstep run with node processes the plant's sample fans out to every reader
process, and each one woken at the normal policy took the CPU from the plant in the
middle of its publishes: six processes, traced (``python benchmarks/run.py trace``,
2026-12-25), the plant's three publishes took 400 us of an 837 us sample, one of them
202 us for its four reader processes. With the readers under ``SCHED_BATCH`` the plant
sends its sample and blocks for the commands, and as the plant stays at the normal
policy, the commands' arrival wakes it ahead of the readers. A 30 s ``pd_appf`` with
six processes took 18.1 s against 22.2 s, grouped 12.8 s against 12.7 s (medians of 3
taking turns; ``benchmarks/results.md``, "The plant's readers under SCHED_BATCH"). The
orchestrator asks it of every node process but the plant's in a lockstep run
(:attr:`flexarm_ros.runs.request.RunRequest.readers_batched`).

:func:`apply_scheduling` puts every thread of the process (the middleware's receive
threads included; threads made later inherit it) under ``SCHED_FIFO`` and on the
chosen CPUs, and locks its memory. Where the kernel refuses, it says so and the
process runs on as it was.

Fast DDS's sender thread (``dds.asyn.*``, one per participant: it resends what
reliable readers missed, and a late joiner's history) goes under ``SCHED_RR`` at the
same priority (:mod:`flexarm_ros.ros.threads`), and so it does in a process that
inherited ``SCHED_FIFO`` (``chrt -f N ros2 run ...``) with ``rt_priority`` 0. In Fast
DDS 2.14 it waits for a writer that is removing a sample from its history by spinning
(``FlowControllerImpl::run``), and under ``SCHED_FIFO`` a spinning thread gives its CPU
to no thread of its own priority. Seen once here (1 kHz, six processes): the plant's
sender had taken 78 s of CPU in the run's first 88 s, py-spy found the plant's own
thread waiting in such a removal, and the plant fell behind the wall clock. Round-robin
behaves as FIFO while the thread sleeps and wakes, but cuts a spin at the end of its
time slice (``sched_rr_timeslice_ms``, 100 ms here), when the thread it waits for gets
the CPU. One priority below the rest, or under the normal scheduler, the sender cost
missed deadlines in side-by-side runs (the figures are in ``benchmarks/results.md``,
"Realtime mode"), presumably as its resends waited and a reliable reader hands on no
later sample before a missing one.

What each setting was worth at 250-1000 Hz is in ``benchmarks/results.md`` ("Realtime
mode").
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import os
from dataclasses import dataclass
from typing import Any

from flexarm_ros.model.schema import ConfigError, spec_default
from flexarm_ros.ros.cpu_latency import MAX_US, CpuLatency
from flexarm_ros.ros.params import declare
from flexarm_ros.ros.threads import SETTLE_S, each_thread, senders_round_robin

_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class SchedulingParams:
    """How a node process is scheduled (the plant node's, the controllers' and the
    recorder's)."""

    rt_priority: int = spec_default(
        0, "1", "SCHED_FIFO priority of every thread of this process, 1-98; 0: the normal "
        "scheduler", low=0, high=98)
    cpus: str = spec_default("", "1", "the CPUs this process runs on, e.g. 1, '0,1' or "
                             "0-1 ('': any)")
    lock_memory: bool = spec_default(False, "1", "mlockall: keep every page of this "
                                     "process in RAM (no page fault on a deadline)")
    cpu_latency_us: int = spec_default(
        -1, "us", "hold every CPU able to wake within this many microseconds while the "
        "process lives (/dev/cpu_dma_latency; 0: idle CPUs poll); -1: ask nothing",
        low=-1, high=MAX_US)
    batch: bool = spec_default(
        False, "1", "SCHED_BATCH: this process's threads, woken by a message, do not "
        "preempt the thread that sent it (a lockstep plant's readers); false: the normal "
        "scheduler")

    def validate(self, where: str) -> None:
        """Refuse CPUs this process may not use, and two policies at once."""
        check_cpus(self.cpus, where=where)
        if self.batch and self.rt_priority:
            raise ConfigError(f"{where} batch with rt_priority {self.rt_priority}; allowed: "
                              "one policy (batch for SCHED_BATCH, rt_priority for "
                              "SCHED_FIFO)")


SCHEDULING_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SchedulingParams)}
"""The defaults of :class:`SchedulingParams`: the normal scheduler, any CPU."""


def check_cpus(cpus: str, available: set[int] | None = None,
               where: str = "parameter") -> set[int]:
    """The CPUs named by ``cpus`` (``1``, ``'0,2-3'``; '' is every CPU this process may
    use), each one this process may use (``where`` names the setting in an error)."""
    allowed = available if available is not None else os.sched_getaffinity(0)
    text = str(cpus).strip()
    if not text:
        return set(allowed)
    out: set[int] = set()
    for part in text.split(","):
        low, sep, high = part.strip().partition("-")
        if not low.isdigit() or (sep and not high.isdigit()):
            raise ConfigError(f"{where} cpus: {text!r}; allowed: CPU numbers and ranges "
                              f"such as 1, '0,1' or '0-1', of {sorted(allowed)}")
        out.update(range(int(low), int(high if sep else low) + 1))
    if not out or not out <= allowed:
        raise ConfigError(f"{where} cpus: {text!r} names CPUs this process cannot use; "
                          f"allowed: some of {sorted(allowed)}")
    return out


def apply_scheduling(p: SchedulingParams) -> list[str]:
    """Apply ``p`` to every thread of this process (threads made later inherit it).
    Returns one line per setting: what holds now, or why it does not."""
    said: list[str] = []
    if p.cpus:
        cpus = check_cpus(p.cpus)
        try:
            each_thread(lambda tid: os.sched_setaffinity(tid, cpus))
            said.append(f"on CPUs {sorted(cpus)}")
        except OSError as exc:
            said.append(f"CPU affinity refused ({exc.strerror}): on any CPU")
    if p.lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            said.append("memory locked")
        else:
            said.append(f"mlockall refused ({os.strerror(ctypes.get_errno())}): memory "
                        "may page")
    if p.cpu_latency_us >= 0:
        held = CpuLatency(p.cpu_latency_us).hold()
        _HELD.append(held)              # for the process's life: its exit lets go
        said.append(f"CPU wake-up latency {held.said}")
    if p.rt_priority:
        try:
            each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO,
                                                          os.sched_param(p.rt_priority)))
            said.append(f"SCHED_FIFO priority {p.rt_priority}"
                        + _senders_said(senders_round_robin(SETTLE_S)))
        except OSError as exc:
            said.append(f"SCHED_FIFO refused ({exc.strerror}; it needs root or "
                        "CAP_SYS_NICE and an rtprio limit): the normal scheduler")
    elif os.sched_getscheduler(0) == os.SCHED_FIFO:     # inherited (chrt -f N ...)
        said.append(f"SCHED_FIFO priority {os.sched_getparam(0).sched_priority}, inherited"
                    + _senders_said(senders_round_robin(SETTLE_S))
                    + ("; batch not applied over it" if p.batch else ""))
    elif p.batch:
        try:
            each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_BATCH,
                                                          os.sched_param(0)))
            said.append("SCHED_BATCH")
        except OSError as exc:
            said.append(f"SCHED_BATCH refused ({exc.strerror}): the normal scheduler")
    return said


_HELD: list[CpuLatency] = []
"""The CPU latency requests this process holds (``cpu_latency_us``)."""


def _senders_said(senders: list[str]) -> str:
    """What the scheduling line adds for the senders put under SCHED_RR."""
    return f" ({', '.join(senders)}, Fast DDS's sender, SCHED_RR)" if senders else ""


def schedule(node: Any) -> None:
    """Declare :class:`SchedulingParams` on ``node`` and apply them to its process,
    logging what holds."""
    if said := apply_scheduling(declare(node, SchedulingParams, SCHEDULING_DEFAULTS)):
        node.get_logger().info("scheduling: " + "; ".join(said))
