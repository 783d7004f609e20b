"""Allocate a ROS domain per run, so that concurrent runs never cross-talk.

A domain is held by an exclusive ``flock`` on a file in the system's temporary
directory, which works across processes and users of one machine, and is freed
by the kernel even if the holder is killed.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import time
from pathlib import Path

from flexarm_ros.ros.shm import remove_dead_ports

FIRST_DOMAIN = 1
LAST_DOMAIN = 101  # ROS 2 recommends 0-101 on Linux (ephemeral port limits)
COOL_DOWN_S = 20.0
"""How long a released domain is left alone while others are free [s]."""


class DomainLease:
    """An exclusive claim on one ROS domain ID; release it with :meth:`release`."""

    def __init__(self, domain_id: int, fd: int) -> None:
        self.domain_id = domain_id
        self._fd = fd

    def release(self) -> None:
        """Free the domain for other runs."""
        if self._fd >= 0:
            os.ftruncate(self._fd, 0)   # when it was released (see COOL_DOWN_S)
            os.pwrite(self._fd, f"{time.time()!r}\n".encode(), 0)
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.release()


def lock_dir() -> Path:
    """Directory of the lock files."""
    path = Path(tempfile.gettempdir()) / "flexarm_ros_domains"
    path.mkdir(mode=0o777, exist_ok=True)
    return path


def allocate_domain() -> DomainLease:
    """Claim the first free domain in ``[FIRST_DOMAIN, LAST_DOMAIN]``.

    Raises
    ------
    RuntimeError
        When every domain is taken.
    """
    span = LAST_DOMAIN - FIRST_DOMAIN + 1
    start = FIRST_DOMAIN + os.getpid() % span
    # A domain released less than COOL_DOWN_S ago is skipped while another is free: a
    # process of the run before may still be leaving it, and what it still sends (a
    # latched e-stop, transient-local samples) would reach the new run's nodes.
    for cool in (True, False):
        for i in range(span):
            domain = FIRST_DOMAIN + (start - FIRST_DOMAIN + i) % span
            lease = _try(domain, cool)
            if lease is not None:
                remove_dead_ports(domain)   # what killed nodes left there (ros/shm.py)
                return lease
    raise RuntimeError(f"all ROS domains {FIRST_DOMAIN}-{LAST_DOMAIN} are in use")


def _try(domain: int, cool: bool) -> DomainLease | None:
    """The lease of ``domain`` if it is free (and, with ``cool``, not just released)."""
    fd = os.open(lock_dir() / f"domain_{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    if cool and time.time() - _released_at(fd) < COOL_DOWN_S:
        os.close(fd)
        return None
    return DomainLease(domain, fd)


def _released_at(fd: int) -> float:
    """When the domain was last released [s since the epoch] (0: never, or unreadable)."""
    try:
        return float(os.pread(fd, 64, 0).decode() or 0.0)
    except (ValueError, OSError):
        return 0.0
