"""Fast DDS shared-memory ports that no process holds any more.

A node process killed (SIGKILL, a crash) leaves its Fast DDS shared-memory listening
ports in ``/dev/shm``: ``fastrtps_port<N>`` and its ``sem.fastrtps_port<N>_mutex``. 446 of
them had piled up on this machine. With them there, a realtime plant's samples stopped
for 3 s while a controller was stopped (twice), and py-spy caught a plant's thread in
Fast DDS 2.14's ``SharedMemTransport::push_discard -> find_port -> open_port_internal``
(``posix_fallocate``, and ``Port::is_zombie``'s ``unlink``); with them removed the same
tests passed. A small reproduction did not stall, so that link is not proven.
``fastdds shm clean`` looks only at ports with a lock file (``fastrtps_port<N>_el``), which
a live port has here and these had not, so it leaves them; here a port counts as dead
when no process maps it (``/proc/*/maps``).

Only the ports of one domain are looked at (Fast DDS numbers them as its UDP ports,
``7400 + 250 * domain`` onwards), and the caller holds that domain
(:mod:`flexarm_ros.runs.domains`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PORT_BASE, DOMAIN_GAIN = 7400, 250
"""RTPS port numbering (PB, DG): domain ``d`` owns ports ``PB + DG d`` to ``PB + DG (d+1) - 1``."""
PORT_FILE = re.compile(r"^(?:sem\.)?fastrtps_port(\d+)(?:_mutex|_el|_sl)?$")
"""A port's files: the port, its mutex and its lock files."""


def mapped_files() -> set[str]:
    """Every file under ``/dev/shm`` some process of this machine maps, as
    ``/proc/*/maps`` names them (the processes whose maps this user may read)."""
    held: set[str] = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/maps") as maps:
                held.update(line.split(None, 5)[5].strip() for line in maps
                            if "/dev/shm/" in line)
        except (OSError, IndexError):
            continue            # gone meanwhile, or not ours to read
    return held


def dead_ports(domain_id: int, shm_dir: Path = SHM_DIR) -> list[Path]:
    """The files of the ports of ``domain_id`` in ``shm_dir`` whose port segment no
    process maps (a live port's listener maps it for its whole life; its mutex and lock
    files are not mapped, so they go only with a dead port)."""
    low = PORT_BASE + DOMAIN_GAIN * domain_id
    try:
        names = os.listdir(shm_dir)
    except OSError:
        return []
    files: dict[int, list[str]] = {}
    for n in names:
        if (m := PORT_FILE.match(n)) and low <= (port := int(m.group(1))) < low + DOMAIN_GAIN:
            files.setdefault(port, []).append(n)
    if not files:
        return []
    held = mapped_files()
    return [shm_dir / n for port, group in sorted(files.items())
            if str(shm_dir / f"fastrtps_port{port}") not in held for n in sorted(group)]


def remove_dead_ports(domain_id: int, shm_dir: Path = SHM_DIR) -> int:
    """Remove :func:`dead_ports` of ``domain_id``; return how many files went."""
    removed = 0
    for path in dead_ports(domain_id, shm_dir):
        try:
            path.unlink()
            removed += 1
        except OSError:         # another user's, or removed meanwhile
            pass
    return removed
