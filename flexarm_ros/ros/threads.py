"""This process's threads, and Fast DDS's sender threads under a realtime policy.

Fast DDS 2.14's asynchronous sender thread (``dds.asyn.*``, one per participant, made
with the participant's first node) waits for a writer that is removing a sample from its
history by spinning (``FlowControllerImpl::run``). Under ``SCHED_FIFO`` a spinning thread
gives its CPU to no thread of its priority, so the writer it waits for never runs where
the spinners hold every CPU: :mod:`flexarm_ros.ros.realtime` puts the sender under
``SCHED_RR`` (round-robin cuts the spin at the end of its time slice). A process that
inherited ``SCHED_FIFO`` (``chrt -f 1 ...``) gets the same from
:func:`senders_round_robin`: its threads all start under FIFO, the sender with them.
Seen in a ``make test`` whose realtime tests ran under ``chrt -f 1`` (2026-12-24): two
sender threads of the pytest process had spun for 5 minutes (336 s of CPU), holding both
CPUs, and the rest of the machine waited (load average 50-83).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable

SENDER_THREAD = "dds.asyn."
"""Name prefix of Fast DDS's asynchronous sender threads, put under SCHED_RR."""


def each_thread(apply: Callable[[int], None]) -> None:
    """``apply(tid)`` for every thread of this process (one that has just ended is
    skipped)."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [threading.get_native_id()]
    for tid in tids:
        try:
            apply(tid)
        except ProcessLookupError:
            pass


def thread_name(tid: int) -> str:
    """The name of thread ``tid`` of this process ('' if it has ended)."""
    try:
        with open(f"/proc/self/task/{tid}/comm") as f:
            return f.read().strip()
    except OSError:
        return ""


SETTLE_S = 0.1
"""How long :func:`senders_round_robin` waits at most for a new sender to be named [s]."""


def senders_round_robin(settle_s: float = 0.0) -> list[str]:
    """Put this process's Fast DDS sender threads that run under ``SCHED_FIFO`` under
    ``SCHED_RR`` at the same priority; return their names (none under the normal
    scheduler, or where the kernel refuses). Call it once a participant has its first
    node: a sender made later starts under the policy of the thread that made it.

    A thread Fast DDS has just made carries its creator's name until it first runs and
    names itself, and under ``SCHED_FIFO`` it runs only once the creator blocks: right
    after a node was made, the sender of zygote-forked nodes was often not yet called
    ``dds.asyn.*``. With ``settle_s`` a process under a realtime policy sleeps a
    millisecond at a time, up to that long, until it sees a sender (moved now or
    before)."""
    if os.sched_getscheduler(0) not in (os.SCHED_FIFO, os.SCHED_RR):
        return []
    moved: list[str] = []
    seen = [False]

    def round_robin(tid: int) -> None:
        if not (name := thread_name(tid)).startswith(SENDER_THREAD):
            return
        seen[0] = True
        if os.sched_getscheduler(tid) == os.SCHED_FIFO:
            os.sched_setscheduler(tid, os.SCHED_RR, os.sched_getparam(tid))
            moved.append(name)
    deadline = time.monotonic() + settle_s
    while True:
        try:
            each_thread(round_robin)
        except OSError:     # not permitted: the spin stays possible, as before
            break
        if seen[0] or time.monotonic() >= deadline:
            break
        time.sleep(0.001)
    return sorted(moved)
