"""Ask the kernel for a CPU wake-up latency while a run goes (``/dev/cpu_dma_latency``).

Linux's PM QoS interface (``Documentation/power/pm_qos_interface.rst``): a process
that writes a latency [us] to ``/dev/cpu_dma_latency`` and keeps the file open keeps
every CPU out of the idle states that take longer than that to leave; closing the file
(or the process ending, however it ends) takes the request back. At 0 an idle CPU polls
instead of halting. ``cyclictest`` holds 0 for its whole run by default, and realtime
guides for ROS 2 ask for the same.

Why a run asks for it: in a lockstep graph across processes each sample crosses from
the plant's process to the controllers' and back, and each crossing wakes a thread on
a CPU that had gone idle in between. In a virtual machine (this one: Firecracker, the
``haltpoll`` idle driver with ``guest_halt_poll_ns=0``) a halted virtual CPU is woken by
the host, which took much of a sample's time: 30 s of ``pd_appf --grouped``, median of 3
taking turns, 13.2 s held against 17.4 s; realtime at 1 kHz (grouped, SCHED_FIFO 80)
0.14 % of the deadlines missed against 0.55 %. In one process it made the run slower
(0.90x), so :attr:`~flexarm_ros.runs.request.RunRequest.cpu_latency_asked` holds it with
node processes only (``benchmarks/results.md``, "CPU wake-up latency").

The cost: while it is held an idle CPU spins instead of resting, on every CPU of the
machine (the request is system-wide), so it draws power; it is taken back the moment
the run ends. A process that may not open the file (not root, or no such file in a
container) runs on without it and says why.

A forked child does not hold the parent's request: it closes its copy of the file at
once (:func:`os.register_at_fork`), so a node process or a zygote forked while a run
holds it never keeps the request alive after the run.
"""

from __future__ import annotations

import os
import struct
import weakref
from types import TracebackType

DEVICE = "/dev/cpu_dma_latency"
"""The PM QoS CPU latency device."""
MAX_US = 2_000_000_000
"""The largest request the kernel takes [us] (``PM_QOS_CPU_LATENCY_DEFAULT_VALUE``, also
what it reads back when nobody asks for less)."""


class CpuLatency:
    """A held request for a CPU wake-up latency of at most ``us`` [us] (``None``: none
    asked). Use as a context manager; :attr:`said` says what holds."""

    def __init__(self, us: int | None, device: str = DEVICE) -> None:
        if us is not None and not 0 <= us <= MAX_US:
            raise ValueError(f"cpu latency {us} us; allowed: 0 to {MAX_US} us")
        self.us = us
        self.device = device
        self._fd: int | None = None
        self.said = "not asked"
        """What holds: ``"0 us, held"``, ``"not asked"`` or why it could not be held."""

    @property
    def held(self) -> bool:
        """The request is held now."""
        return self._fd is not None

    def __enter__(self) -> CpuLatency:
        return self.hold()

    def hold(self) -> CpuLatency:
        """Ask for the latency (nothing if ``us`` is None or it is held already); what
        holds is in :attr:`said`."""
        if self.us is None or self._fd is not None:
            return self
        try:
            fd = os.open(self.device, os.O_WRONLY | os.O_CLOEXEC)
        except OSError as exc:
            self.said = f"not held ({self.device}: {exc.strerror})"
            return self
        try:
            os.write(fd, struct.pack("=i", self.us))
        except OSError as exc:
            os.close(fd)
            self.said = f"not held ({self.device}: {exc.strerror})"
            return self
        self._fd = fd
        _HELD.add(self)
        self.said = f"{self.us} us, held"
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Take the request back (nothing if it is not held)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            _HELD.discard(self)
            os.close(fd)


def current_us(device: str = DEVICE) -> int:
    """The latency the kernel keeps to now, over every request [us] (:data:`MAX_US` when
    nobody asks for less); raises :class:`OSError` where the device cannot be read."""
    fd = os.open(device, os.O_RDONLY | os.O_CLOEXEC)
    try:
        return int(struct.unpack("=i", os.read(fd, 4))[0])
    finally:
        os.close(fd)


_HELD: weakref.WeakSet[CpuLatency] = weakref.WeakSet()
"""This process's held requests."""


def _close_in_child() -> None:
    """A forked child lets go of its parent's requests (closes its copies of the files;
    the parent's stay open)."""
    for request in list(_HELD):
        request.close()


os.register_at_fork(after_in_child=_close_in_child)
