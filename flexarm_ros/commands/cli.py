"""The ``flexarm`` command: one entry point, one module per sub-command.

Exit status: 0 success, 1 a run that failed, 2 bad usage or configuration.
A mistake of the user's (a bad value, a missing file) is reported in one line
on stderr, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from flexarm_ros.model.schema import ConfigError, UsageError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2

# name -> (module, help). Each module has ``add_arguments(parser)`` and ``run(args) -> int``.
COMMANDS: dict[str, tuple[str, str]] = {
    "model": ("flexarm_ros.commands.model", "print the modal frequencies and damping ratios"),
    "shaper": ("flexarm_ros.commands.shaper", "print a shaper's impulses, or draw sensitivity "
               "curves"),
    "identify": ("flexarm_ros.commands.identify", "fit the beam's modes from a bag of the "
                 "identify scenario; write a modal: section"),
    "run": ("flexarm_ros.commands.run", "run one scenario's graph and record a bag"),
    "suite": ("flexarm_ros.commands.suite", "run every scenario of a suite"),
    "sweep": ("flexarm_ros.commands.sweep", "many runs over a grid or a random sample, on "
              "Dask"),
    "replay": ("flexarm_ros.commands.replay", "republish a bag's topics"),
    "report": ("flexarm_ros.commands.report", "figures, Table 2 and metrics from bags"),
    "bag": ("flexarm_ros.commands.bag", "check a bag, or recover a damaged one"),
    "demo": ("flexarm_ros.commands.demo", "the main job of make demo"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, as argparse does
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _chosen(argv: Sequence[str]) -> str | None:
    """The sub-command named in ``argv`` (its first word that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The top-level parser, every sub-command listed from :data:`COMMANDS`.

    Only the module of the sub-command named in ``argv`` is imported (for its options
    and its ``run``): ``flexarm --help`` and a light command start without numba,
    scipy or rclpy.
    """
    parser = _Parser(prog="flexarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    chosen = _chosen(argv)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            mod = importlib.import_module(module)
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


FORKING = ("run", "suite")
"""The commands that start node processes, from a zygote (:mod:`flexarm_ros.runs.forked`)."""


def _prepare_start_up(argv: list[str]) -> None:
    """Before the command's own imports, for a command that runs a graph: start the node
    zygote, so that the two overlap, when it will start node processes; in process, turn
    the garbage collector off until the runner freezes the heap
    (:func:`~flexarm_ros.ros.params.collect_later`)."""
    if _chosen(argv) not in FORKING or {"-h", "--help"} & set(argv):
        return
    if "--in-process" in argv:
        from flexarm_ros.ros.params import collect_later

        collect_later()
    else:
        from flexarm_ros.runs.forked import prestart

        prestart()


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``flexarm``; return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    _prepare_start_up(argv)
    args = build_parser(argv).parse_args(argv)
    try:
        return int(args._run(args))
    except (ConfigError, UsageError) as exc:
        print(f"flexarm {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"flexarm {args.command}: interrupted", file=sys.stderr)
        return EXIT_FAILED
    except BrokenPipeError:
        # The reader of our output went away (``| head``): say so once, and keep the
        # interpreter from failing again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print(f"flexarm {args.command}: error: output closed by its reader (broken pipe); "
              "allowed: read it to the end, or redirect it to a file", file=sys.stderr)
        return EXIT_USAGE


def entry() -> NoReturn:
    """The ``flexarm`` executable: :func:`main`, then a quick exit
    (:func:`flexarm_ros.runs.launch.exit_now`; a program that calls :func:`main`
    itself keeps its own exit).

    The linear algebra libraries get one thread, as in a node process, unless the user
    set ``OPENBLAS_NUM_THREADS`` and the like (:func:`~flexarm_ros.runs.launch.one_math_thread`,
    before numpy loads). Every command's matrices are small or tall and thin, and the
    idle OpenBLAS threads spin on the other CPU. Measured on 2 CPUs, four or three
    runs each, taking turns: ``flexarm run pd --duration 0.5 --in-process`` took 2.29 s
    of CPU on average with the default threads, 1.96 s with one; ``flexarm identify`` of
    a 30 s bag took 6.11-6.51 s (8.0-9.1 s of CPU) with the default, 4.87-5.35 s (4.9-5.3
    s of CPU) with one, and wrote the same modal file."""
    from flexarm_ros.runs.launch import exit_now, one_math_thread

    one_math_thread()
    exit_now(main())


if __name__ == "__main__":
    entry()
