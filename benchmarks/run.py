"""``make bench``: run every benchmark and write benchmarks/results.md.

Each figure is measured here, now; comparisons are ratios of runs made side by
side in this one process. Pass section names to run only some of them:
``python benchmarks/run.py commands threads core calls graph floor realtime rtfloor scaling
recorder profile sweep replay testcpu suite cpulatency trace batch transport``.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

# What is measured in this process (the core loop, the kernels, the scaling) runs with
# one BLAS thread, as in every ``flexarm`` command and node process (before numpy
# loads); ``math_threads`` times both settings in processes of their own.
from flexarm_ros.runs.launch import one_math_thread  # noqa: E402

one_math_thread()

import commands  # noqa: E402
import core_loop  # noqa: E402
import cpu_latency  # noqa: E402
import floor  # noqa: E402
import graph  # noqa: E402
import kernel_calls  # noqa: E402
import lockstep_choices  # noqa: E402
import math_threads  # noqa: E402
import numpy  # noqa: E402
import recorder  # noqa: E402
import replay  # noqa: E402
import rt_floor  # noqa: E402
import sample_trace  # noqa: E402
import scaling  # noqa: E402
import scipy  # noqa: E402
import suite_cpu  # noqa: E402
import sweep  # noqa: E402

SECTIONS = ("commands", "threads", "core", "calls", "graph", "floor", "realtime", "rtfloor",
            "scaling", "recorder", "profile", "sweep", "replay", "testcpu", "suite",
            "cpulatency", "trace", "batch", "transport")


def cpu() -> str:
    """The CPU's model name and widest vector unit (figures differ by ~2x between the
    machines this workplace lends: an AVX2 EPYC ran the in-process graph 1.8x slower
    than the machine before it, and the six-process graph as fast)."""
    info = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else ""
    name = next((line.split(":", 1)[1].strip() for line in info.splitlines()
                 if line.startswith("model name")), platform.processor() or "unknown CPU")
    flags = set(next((line.split(":", 1)[1].split() for line in info.splitlines()
                      if line.startswith("flags")), []))
    vector = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    return f"{name} ({vector}, {os.cpu_count()} cores)"


def machine() -> list[str]:
    """The machine the figures come from."""
    from importlib.metadata import version

    import rclpy  # noqa: F401 - its version is the wheel's

    return ["## Machine", "",
            "The latest run's; each section says when and where it was measured.", "",
            f"- {cpu()}, {platform.machine()}, {platform.system()} "
            f"{platform.release()}",
            f"- Python {platform.python_version()}, numpy {numpy.__version__}, scipy "
            f"{scipy.__version__}, rclpy {version('ros-jazzy-rclpy')}, RMW Fast DDS",
            f"- measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}", ""]


def profile(duration: float = 10.0) -> list[str]:
    """Where one in-process lockstep run spends its time (pyinstrument)."""
    from pyinstrument import Profiler

    from flexarm_ros.model.paths import default_config
    from flexarm_ros.runs.orchestrator import RunRequest, run
    from flexarm_ros.runs.scenarios import load_scenario

    prof = Profiler(interval=0.001)
    with tempfile.TemporaryDirectory() as tmp:
        prof.start()
        run(RunRequest(load_scenario(graph.SCENARIO), default_config(), Path(tmp),
                       duration_s=duration, in_process=True))
        prof.stop()
    session = prof.last_session
    frames = {}

    def walk(frame: object) -> None:
        for child in frame.children:  # type: ignore[attr-defined]
            if not child.is_synthetic:   # self time sits in synthetic '[self]' leaves
                key = f"{child.function} ({Path(child.file_path or '?').name})"
                frames[key] = frames.get(key, 0.0) + child.total_self_time
            walk(child)

    walk(session.root_frame())
    total = sum(frames.values())
    top = sorted(frames.items(), key=lambda kv: -kv[1])[:12]
    rows = [f"| {name} | {t:.2f} | {t / total * 100:.0f} % |" for name, t in top]
    return ["## Where the time goes (pyinstrument, one process, 10 s of zvd_p50_is_appf)", "",
            "| function (self time) | s | share |", "|---|---|---|", *rows, "",
            "Self time per function, including the start-up and the summary read. The "
            "orchestrator's own line is the time spent inside the executor's C++ spin "
            "(DDS delivery and the rmw layer).", ""]


def main(argv: list[str]) -> int:
    """Run the chosen sections (default all) and write results.md: its sections in the
    order of :data:`SECTIONS`, those not chosen kept from the earlier file as they are."""
    chosen = argv or list(SECTIONS)
    unknown = [name for name in chosen if name not in SECTIONS]
    if unknown:
        print(f"benchmarks/run.py: unknown section {unknown[0]!r}; allowed: "
              f"{', '.join(SECTIONS)}", file=sys.stderr)
        return 2
    by_section = _earlier_sections(HERE / "results.md", chosen)
    out = ["# Benchmarks", "", "Written by `make bench` (`python benchmarks/run.py`).", "",
           *machine()]
    steps = {
        "commands": lambda: commands.whole_commands(),
        "threads": lambda: math_threads.compare(),
        "core": lambda: core_loop.run(),
        "calls": lambda: kernel_calls.calls(),
        "graph": lambda: graph.lockstep() + graph.recorder_writer(),
        "floor": lambda: floor.floor(),
        "realtime": lambda: graph.realtime(),
        "rtfloor": lambda: rt_floor.rt_floor(),
        "scaling": lambda: scaling.elements() + scaling.truncation(),
        "recorder": lambda: recorder.sustained() + _bag_size(),
        "profile": lambda: profile(),
        "sweep": lambda: sweep.throughput(),
        "replay": lambda: replay.fast_replay(),
        "testcpu": lambda: suite_cpu.measure(),
        "suite": lambda: commands.suite_jobs(),
        "cpulatency": lambda: cpu_latency.cpu_latency(),
        "trace": lambda: sample_trace.sample_trace(),
        "batch": lambda: lockstep_choices.reader_scheduling(),
        "transport": lambda: lockstep_choices.plant_transport(),
    }
    for name in chosen:
        t0 = time.perf_counter()
        print(f"benchmark {name} ...", flush=True)
        lines = steps[name]()
        by_section[name] = [*lines[:2], f"Command: `python benchmarks/run.py {name}`", "",
                      f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
                      f"{cpu()}.", "", *lines[2:]]
        print(f"  {time.perf_counter() - t0:.0f} s", flush=True)
        sections = [line for n in SECTIONS if n in by_section for line in by_section[n]]
        (HERE / "results.md").write_text("\n".join(out + sections))  # a failure keeps these
    print(f"wrote {HERE / 'results.md'}")
    return 0


def _earlier_sections(path: Path, chosen: list[str]) -> dict[str, list[str]]:
    """The sections of an earlier results.md that this run does not measure again (a
    section is the lines from its heading to the next, and names its command)."""
    if not path.is_file():
        return {}
    blocks: list[list[str]] = []
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            blocks.append([])
        if blocks:
            blocks[-1].append(line)
    kept: dict[str, list[str]] = {}
    owner: str | None = None            # a block without a command line: the one before's
    for block in blocks:
        text = "\n".join(block)
        owner = next((n for n in SECTIONS if f"Command: `python benchmarks/run.py {n}`"
                      in text), None if block[0] == "## Machine" else owner)
        if owner is not None and owner not in chosen:
            kept.setdefault(owner, []).extend(block)
    return kept


def _bag_size() -> list[str]:
    from flexarm_ros.model.paths import default_config
    from flexarm_ros.runs.orchestrator import RunRequest, run
    from flexarm_ros.runs.scenarios import load_scenario

    with tempfile.TemporaryDirectory() as tmp:
        r = run(RunRequest(load_scenario(graph.SCENARIO), default_config(), Path(tmp),
                           duration_s=30.0, in_process=True))
        return recorder.bag_size(Path(r.bag), r.sim_time_s)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
