"""Write a bag in a helper process, so the recorder's callbacks only queue bytes.

The MCAP writer is pure Python: about 3 us per message, which in a lockstep run
is a quarter of the executor's step (benchmarks/results.md). rosbag2 moves its
storage writes off the subscription callbacks onto a writer thread. In Python a
thread would still hold the interpreter lock, so :class:`BagWriterProcess`
hands batches of messages to a child process (``python -m
flexarm_ros.bag.writer_process DIR CHUNK_BYTES``), which writes them with
:class:`~flexarm_ros.bag.writer.BagWriter` on the other core.

Nothing handed over is lost: the child ignores SIGINT and SIGTERM (a Ctrl-C
reaches the whole process group) and finishes the bag, summary and
``metadata.yaml`` included, when the parent closes it, or when the parent dies
and its pipe reaches end of file. Only the batch still being filled (at most
``batch`` messages, or ``flush()``'s period) dies with a killed parent.

Wire format on the child's stdin: pickled tuples, ``("topic", Topic)``,
``("batch", [(topic_name, cdr_bytes, log_ns), ...])`` and ``("close",)``. The
child answers ``ready`` once the file exists and, at the end, one JSON line
of message counts per topic.
"""

from __future__ import annotations

import json
import pickle
import signal
import subprocess
import sys
from pathlib import Path

from flexarm_ros.ros.contract import Topic

READY = b"ready\n"
_CODE_ROOT = Path(__file__).resolve().parents[2]
"""The folder that holds this ``flexarm_ros`` package."""
START_TIMEOUT_S = 30.0
CLOSE_TIMEOUT_S = 60.0


class BagWriteError(RuntimeError):
    """The bag could not be written; the message is one line for the user."""


class BagWriterProcess:
    """The recorder's side: queue messages, send them in batches, close the bag.

    It offers :class:`~flexarm_ros.bag.writer.BagWriter`'s ``add_topic``,
    ``write`` and ``close``, plus :meth:`flush`.
    """

    def __init__(self, directory: Path, chunk_bytes: int, batch: int = 512) -> None:
        self.directory = Path(directory).resolve()
        self.path = self.directory / f"{self.directory.name}_0.mcap"
        self.counts: dict[str, int] = {}
        self._batch: list[tuple[str, bytes, int]] = []
        self._batch_size = batch
        self._closed = False
        try:                            # the usual failure, said before any child starts
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagWriteError(f"cannot write a bag in {self.directory}: "
                                f"{exc.strerror or exc}") from None
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "flexarm_ros.bag.writer_process", str(self.directory),
             str(chunk_bytes)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            cwd=_CODE_ROOT)             # ``-m`` imports from the cwd first: this very code
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._stdin = self._proc.stdin
        self._ready = False
        """The child said ``ready``. Its start (0.12 s, a Python process) is not waited
        for here but at the first batch: what is sent before queues in the pipe."""

    def _wait_ready(self) -> None:
        """Wait for the child's ``ready`` (once); its one-line error if it failed."""
        if self._ready:
            return
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline()     # the child exits at once on a bad path
        if line != READY:
            self._closed = True
            self._proc.wait(timeout=START_TIMEOUT_S)
            raise BagWriteError(self._reason())
        self._ready = True

    @property
    def message_count(self) -> int:
        """Messages handed over so far."""
        return sum(self.counts.values())

    def add_topic(self, topic: Topic) -> None:
        """Register ``topic``'s channel (and its schema) in the bag."""
        self.counts.setdefault(topic.name, 0)
        self._send(("topic", topic))

    def write(self, topic: str, data: bytes, log_ns: int) -> None:
        """Queue one serialised (CDR) message; a full batch goes to the child."""
        self.counts[topic] += 1
        batch = self._batch
        batch.append((topic, data, log_ns))
        if len(batch) >= self._batch_size:
            self.flush()

    def flush(self) -> None:
        """Hand the queued messages to the child (call it from a timer when idle)."""
        if self._batch:
            batch, self._batch = self._batch, []
            self._wait_ready()
            self._send(("batch", batch))

    def close(self) -> None:
        """Send what is queued, let the child finish the bag, and check that it did."""
        if self._closed:
            return
        try:
            self.flush()
            self._wait_ready()
            self._send(("close",))
        finally:
            self._closed = True
            try:
                self._stdin.close()
            except OSError:
                pass
        try:    # the child's output is two short lines: no pipe can fill and block it
            self._proc.wait(timeout=CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            raise BagWriteError(f"bag writer did not finish {self.path} within "
                                f"{CLOSE_TIMEOUT_S:g} s; killed it") from None
        if self._proc.returncode != 0:
            raise BagWriteError(self._reason())
        assert self._proc.stdout is not None
        written = json.loads(self._proc.stdout.read().decode().strip().splitlines()[-1])
        if written != self.counts:
            raise BagWriteError(f"bag writer wrote {written} messages to {self.path}, "
                                f"handed {self.counts}")

    def _send(self, item: tuple) -> None:
        if self._closed:
            raise BagWriteError(f"{self.path} is closed")
        try:
            pickle.dump(item, self._stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._stdin.flush()
        except (BrokenPipeError, ValueError):
            self._closed = True
            self._proc.wait(timeout=CLOSE_TIMEOUT_S)
            raise BagWriteError(self._reason()) from None

    def _reason(self) -> str:
        """The child's one-line error, or how it ended."""
        assert self._proc.stderr is not None
        lines = [ln for ln in self._proc.stderr.read().decode(errors="replace").splitlines()
                 if ln.strip()]
        code = self._proc.returncode
        ended = f"exit status {code}" if code is not None and code >= 0 else f"signal {-code}"
        return lines[-1] if lines else f"bag writer for {self.path} stopped ({ended})"


def _serve(directory: Path, chunk_bytes: int) -> dict[str, int]:
    """The child: write what arrives on stdin until ``close`` or end of file."""
    from flexarm_ros.bag.writer import BagWriter

    writer = BagWriter(directory, chunk_bytes)
    sys.stdout.buffer.write(READY)
    sys.stdout.buffer.flush()
    stdin = sys.stdin.buffer
    try:
        while True:
            try:
                item = pickle.load(stdin)
            except EOFError:                # the parent died: keep what it sent
                break
            if item[0] == "batch":
                write = writer.write
                for topic, data, log_ns in item[1]:
                    write(topic, data, log_ns)
            elif item[0] == "topic":
                writer.add_topic(item[1])
            else:
                break
    finally:
        writer.close()
    return {name: ch.count for name, ch in writer.channels.items()}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the child process; errors are one line on stderr, exit 1."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or not args[1].isdigit():
        print("usage: python -m flexarm_ros.bag.writer_process DIR CHUNK_BYTES",
              file=sys.stderr)
        return 2
    try:
        counts = _serve(Path(args[0]), int(args[1]))
    except OSError as exc:
        print(f"cannot write a bag in {args[0]}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(json.dumps(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
