"""Allocate a ROS domain per run, so that concurrent runs never cross-talk.

A domain is held by an exclusive ``flock`` on a file in the system's temporary
directory, which works across processes and users of one machine, and is freed
by the kernel even if the holder is killed.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import tempfile
from pathlib import Path

FIRST_DOMAIN = 1
LAST_DOMAIN = 101  # ROS 2 recommends 0-101 on Linux (ephemeral port limits)
_CALLS = itertools.count()


class DomainLease:
    """An exclusive claim on one ROS domain ID; release it with :meth:`release`."""

    def __init__(self, domain_id: int, fd: int) -> None:
        self.domain_id = domain_id
        self._fd = fd

    def release(self) -> None:
        """Free the domain for other runs."""
        if self._fd >= 0:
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
    # Each call of a process starts one further on: a domain just released is not the next
    # one taken, while a process of the run before may still be leaving it (its latched
    # e-stop, say, would still reach the new run's nodes).
    start = FIRST_DOMAIN + (os.getpid() + next(_CALLS)) % span
    for i in range(span):
        domain = FIRST_DOMAIN + (start - FIRST_DOMAIN + i) % span
        fd = os.open(lock_dir() / f"domain_{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return DomainLease(domain, fd)
    raise RuntimeError(f"all ROS domains {FIRST_DOMAIN}-{LAST_DOMAIN} are in use")
