"""Command authority: only the graph's own controllers command the plant.

This rclpy build gives a subscription callback no publisher GID (its message info holds
the timestamps and sequence numbers only), and its Fast DDS has no security plugins, so
neither the DDS identity of a message's writer nor SROS2 is available. Commands are
signed instead: a commanding node (``pd_node``, ``ppf_node``, ``excitation_node``, or a
user's own controller) puts ``hmac-sha256:<its node name>:<hex>`` of (name, topic,
stamp, value) under the run's key in the command's ``header.frame_id``; the plant (and
the recorder) accept a command only with a valid signature from a node named in
``allowed_commanders``. The key is a file readable by its owner only
(``command_key_file``), never a ROS parameter value, which any node could read. A
forged or replayed command fails: the name, the stamp and the value are signed.

The key is the authority: ``allowed_commanders`` chooses among the nodes that hold it (a
user's own controller is added there; a second controller started by mistake, or one
renamed with ``-r __node:=...``, is refused). A holder of the key could sign under
another name; keep the key file to the graph's machine and user.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import secrets
import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from flexarm_ros.model.schema import ConfigError, spec_default


@dataclass(frozen=True)
class KeyParams:
    """The run's command key (a parameter of the plant, the recorder and the commanders)."""

    command_key_file: str = spec_default(
        "", "1", "file holding the run's command key: commanders sign with it, the plant "
        "and the recorder refuse commands without a valid signature ('': none, accept all)")


DEFAULT_COMMANDERS = ("pd_node", "ppf_node", "excitation_node")
"""The graph's commanders: the PD (torque), the PPF and the excitation (actuator)."""

NODE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
"""What a ROS 2 node name may be (rcl's rule)."""


@dataclass(frozen=True)
class AuthorityParams(KeyParams):
    """Who may command the plant (parameters of the plant and the recorder)."""

    allowed_commanders: tuple[str, ...] = spec_default(
        DEFAULT_COMMANDERS, "1", "node names whose signed commands are applied (with a "
        "command key; without one, every command is)")


AUTHORITY_DEFAULTS = {"command_key_file": "", "allowed_commanders": DEFAULT_COMMANDERS}
"""The defaults of :class:`AuthorityParams` (a node run by hand: no key)."""


def check_commanders(names: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """``names`` as a tuple, each a valid node name.

    Raises
    ------
    ConfigError
        In one line: the list is empty or a name is not a node name.
    """
    if not names:
        raise ConfigError("parameter allowed_commanders is empty; allowed: one or more "
                          "node names (the default: " + ", ".join(DEFAULT_COMMANDERS) + ")")
    for n in names:
        if not NODE_NAME.fullmatch(n):
            raise ConfigError(f"parameter allowed_commanders: {n!r} is not a node name; "
                              "allowed: letters, digits and _, not starting with a digit")
    return tuple(names)


PREFIX = "hmac-sha256:"
KEY_BYTES = 32
SIGNATURE_HEX = 32
"""The signature is the first 16 bytes of the HMAC, as hex."""


def new_key_file(path: Path) -> Path:
    """Write a fresh random key to ``path`` (mode 0600) and return it."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(secrets.token_bytes(KEY_BYTES).hex().encode())
    return path


def load_key(path: str | Path) -> bytes:
    """The key in ``path`` (hex).

    Raises
    ------
    ConfigError
        In one line: the file is missing, unreadable, or not a key.
    """
    try:
        text = Path(path).read_text().strip()
        key = bytes.fromhex(text)
    except FileNotFoundError:
        raise ConfigError(f"command_key_file {path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"command_key_file {path}: cannot read ({exc.strerror})") from None
    except ValueError:
        raise ConfigError(f"command_key_file {path}: not a hex key; allowed: a file written "
                          "by flexarm run (or 64 hex digits)") from None
    if len(key) < 16:
        raise ConfigError(f"command_key_file {path}: {len(key)}-byte key; allowed: at "
                          "least 16 bytes")
    return key


def _mac(key: bytes, commander: str, topic: str, ns: int, value: float) -> str:
    return _digest(key, commander.encode() + b"\0" + topic.encode()
                   + struct.pack("<qd", ns, value))


@lru_cache(maxsize=64)
def _digest(key: bytes, text: bytes) -> str:
    """The signature's hex of ``text`` (the exact bytes signed, so that 0.0 and -0.0 differ).

    The last few are kept: in one process the commander that signs, the plant and the
    recorder that check compute the same one for each command (1.6 us each).
    """
    mac = _keyed(key).copy()
    mac.update(text)
    return mac.hexdigest()[:SIGNATURE_HEX]


@lru_cache(maxsize=4)
def _keyed(key: bytes) -> hmac.HMAC:
    """The HMAC-SHA256 state after ``key`` (a copy of it costs less than a new one)."""
    return hmac.new(key, digestmod=hashlib.sha256)


def sign(key: bytes, topic: str, ns: int, value: float, commander: str) -> str:
    """The signature by node ``commander`` of the command ``value`` on ``topic`` for the
    sample stamped ``ns``."""
    return f"{PREFIX}{commander}:{_mac(key, commander, topic, ns, value)}"


def refusal(key: bytes, topic: str, ns: int, value: float, frame_id: str,
            allowed: tuple[str, ...] | None = None) -> str | None:
    """Why the command signed ``frame_id`` is not authorized, or None if it is: signed
    under ``key`` by a node in ``allowed`` (None: by any node)."""
    if not frame_id.startswith(PREFIX):
        return "not signed"
    commander, _, mac = frame_id[len(PREFIX):].rpartition(":")
    if not commander or not hmac.compare_digest(_mac(key, commander, topic, ns, value),
                                                mac):
        return "no valid signature"
    if allowed is not None and commander not in allowed:
        return (f"signed by {commander}, which is not in allowed_commanders "
                f"({', '.join(allowed)})")
    return None


def verify(key: bytes, topic: str, ns: int, value: float, frame_id: str,
           allowed: tuple[str, ...] | None = None) -> bool:
    """``frame_id`` is a valid signature of the command, by a node in ``allowed``."""
    return refusal(key, topic, ns, value, frame_id, allowed) is None
