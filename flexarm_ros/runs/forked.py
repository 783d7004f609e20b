"""The orchestrator's side of the zygote (:mod:`flexarm_ros.runs.zygote`): node processes
forked from one pre-imported parent, handled like :class:`subprocess.Popen`.

One zygote serves every run of a process (a suite's runs, a CI script's): started by
:func:`prestart` as early as the command knows it will run nodes in processes, so that
its imports overlap the orchestrator's own, and ended with the process
(:func:`close_shared`, also run at exit).

Why not :mod:`multiprocessing`'s forkserver: its children import the parent's main
script again (a user's CI script without a ``__main__`` guard would run once per
node), and its children can be given neither a session nor a title of their own.

``FLEXARM_ZYGOTE=0`` starts every node with ``exec`` instead, as before (for a
comparison, or a doubt); a zygote that cannot start says so once and falls back to it.
"""

from __future__ import annotations

import atexit
import json
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

SWITCH = "FLEXARM_ZYGOTE"
READY_TIMEOUT_S = 60.0
"""How long the zygote's imports may take on a loaded machine before it is given up."""
UNKNOWN_STATUS = 255
"""The exit status of a node whose zygote died before it (none reaped it to tell)."""


def wanted(env: dict[str, str] | None = None) -> bool:
    """Whether node processes are forked (``FLEXARM_ZYGOTE`` is not ``0``)."""
    return (os.environ if env is None else env).get(SWITCH, "1") != "0"


class ZygoteError(RuntimeError):
    """The zygote could not start, or could not fork a node."""


class Zygote:
    """A zygote process; :meth:`preload` and :meth:`start` talk to it, one at a time."""

    COMMAND = (sys.executable, "-m", "flexarm_ros.runs.zygote")

    def __init__(self) -> None:
        self._proc = subprocess.Popen(
            self.COMMAND, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, start_new_session=True)
        self.owner = os.getpid()
        self.pid = self._proc.pid
        self.exits: dict[int, int] = {}
        self._replies: queue.Queue[dict[str, Any]] = queue.Queue()
        self._lock = threading.Lock()
        self._started = False
        self._errors: list[str] = []
        self._stderr_reader = threading.Thread(target=self._read_errors, daemon=True,
                                               name="zygote-stderr")
        self._stderr_reader.start()
        threading.Thread(target=self._read, daemon=True, name="zygote-reader").start()

    def _read(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            try:
                msg = json.loads(line)
            except ValueError:          # not an answer (the zygote answers in JSON only)
                self._errors.append(": " + line.decode(errors="replace").strip()[-300:])
                continue
            if "exit" in msg:
                self.exits[int(msg["exit"])] = int(msg["status"])
            else:
                self._replies.put(msg)
        self._stderr_reader.join(timeout=5.0)   # its last words, if it said any
        self._replies.put({"error": "the zygote ended" + "".join(self._errors[-1:])})

    def _read_errors(self) -> None:
        assert self._proc.stderr is not None
        for line in self._proc.stderr:
            self._errors.append(": " + line.decode(errors="replace").strip()[-300:])

    def _ask(self, req: dict[str, Any] | None, key: str) -> dict[str, Any]:
        """Send ``req`` (None: only wait for the start-up's answer) and wait for the
        answer that has ``key``."""
        if not self._started:               # the answer to the start-up's imports
            self._started = True
            self._ask(None, "ready")
        if req is not None:
            assert self._proc.stdin is not None
            try:
                self._proc.stdin.write((json.dumps(req) + "\n").encode())
                self._proc.stdin.flush()
            except OSError as exc:
                raise ZygoteError(f"the zygote is gone ({exc})") from None
        try:
            msg = self._replies.get(timeout=READY_TIMEOUT_S)
        except queue.Empty:
            raise ZygoteError(f"no answer from the zygote in {READY_TIMEOUT_S:g} s") from None
        if key not in msg:
            raise ZygoteError(msg.get("error", str(msg)))
        return msg

    def preload(self, modules: list[str]) -> None:
        """Have the zygote import ``modules`` (what it has is not imported again)."""
        with self._lock:
            self._ask({"preload": modules}, "ready")

    def start(self, command: list[str], env: dict[str, str], log: Path) -> ForkedProcess:
        """Fork ``python -m flexarm_ros.runs.launch MODULE ARGS...`` (``command``)."""
        req = {"module": command[3], "argv": command[3:], "env": env, "log": str(log),
               "cwd": os.getcwd(), "title": " ".join(command)}
        with self._lock:
            return ForkedProcess(int(self._ask(req, "pid")["pid"]), self)

    def ended(self) -> bool:
        """Whether the zygote process has exited."""
        return self._proc.poll() is not None

    def close(self, timeout_s: float = 5.0) -> None:
        """End the zygote (it SIGTERMs any child still running)."""
        if self._proc.stdin is not None:
            try:
                self._proc.stdin.close()
            except OSError:
                pass
        try:
            self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()


class ForkedProcess:
    """A node forked by a :class:`Zygote`, with the part of ``Popen``'s interface the
    orchestrator uses: ``pid``, ``returncode``, :meth:`poll`, :meth:`send_signal`,
    :meth:`wait`."""

    def __init__(self, pid: int, zygote: Zygote) -> None:
        self.pid = pid
        self.returncode: int | None = None
        self._zygote = zygote

    def poll(self) -> int | None:
        """The exit status once the zygote has reaped the node, else None (255 for a
        node that has gone after its zygote died, when no one can tell its status)."""
        if self.returncode is None:
            self.returncode = self._zygote.exits.get(self.pid)
            if self.returncode is None and self._zygote.ended() and not _exists(self.pid):
                self.returncode = UNKNOWN_STATUS
        return self.returncode

    def send_signal(self, sig: int) -> None:
        """Signal the node if it still runs (a node's pid stays its own until its parent,
        the zygote, has reaped it and said so)."""
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while (code := self.poll()) is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)
            time.sleep(0.01)
        return code


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


_SHARED: Zygote | None = None


def prestart() -> None:
    """Start this process's zygote now, if nodes are to be forked and none is up."""
    global _SHARED
    if wanted() and (_SHARED is None or _SHARED.owner != os.getpid() or _SHARED.ended()):
        _SHARED = Zygote()      # (a forked copy of a process does not own its zygote)


def shared_pids() -> set[int]:
    """The pid of this process's zygote, if it has one (a set, maybe empty)."""
    if _SHARED is not None and _SHARED.owner == os.getpid() and not _SHARED.ended():
        return {_SHARED.pid}
    return set()


def close_shared() -> None:
    """End this process's zygote, if it has one."""
    global _SHARED
    if _SHARED is not None and _SHARED.owner == os.getpid():
        _SHARED.close()
    _SHARED = None


atexit.register(close_shared)


class Launcher:
    """Starts a run's processes, each with its output in ``logs/NAME.log``: forked from
    this process's zygote once it has imported ``modules``, or with ``exec``
    (``FLEXARM_ZYGOTE=0``, or a zygote that did not come up)."""

    def __init__(self, modules: list[str], env: dict[str, str], logs: Path) -> None:
        self.env, self.logs, self.modules = env, logs, modules
        self._handles: list[IO[bytes]] = []
        self._zygote: Zygote | None = None
        self._asked = not wanted(env)
        if not self._asked:
            prestart()

    def _fork_from(self) -> Zygote | None:
        if not self._asked:
            self._asked = True
            try:
                assert _SHARED is not None
                _SHARED.preload(self.modules)
                self._zygote = _SHARED
            except ZygoteError as exc:
                print(f"flexarm: the node zygote did not start ({exc}); starting each "
                      "node with exec", file=sys.stderr)
                close_shared()
        return self._zygote

    def start(self, name: str, command: list[str], extra_env: Mapping[str, str] | None = None
              ) -> ForkedProcess | subprocess.Popen[bytes]:
        """Start ``command`` (``python -m flexarm_ros.runs.launch MODULE ...``) as ``name``,
        with ``extra_env`` in its environment besides the launcher's.

        Raises :class:`ZygoteError` when the zygote, up and forking, fails to fork."""
        log = self.logs / f"{name}.log"
        env = {**self.env, **(extra_env or {})}
        zygote = self._fork_from()
        if zygote is not None:
            return zygote.start(command, env, log)
        handle = open(log, "wb")
        self._handles.append(handle)
        return subprocess.Popen(command, env=env, stdout=handle,
                                stderr=subprocess.STDOUT, start_new_session=True)

    def close(self) -> None:
        """Close the log files of the ``exec``'d processes (the zygote stays, for the
        process's next run)."""
        for handle in self._handles:
            handle.close()
