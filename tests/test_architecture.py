"""The layout holds: layers (import-linter), no import cycle between any two modules,
thin nodes, a ROS-free core, and a CLI that starts without the heavy packages."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import grimp
import pytest
from conftest import REPO

PACKAGES = ("flexarm_ros", "plant_node", "controllers")
NODE_MODULES = sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*_node.py"))
CORES = ("controllers.config", "controllers.shapers", "controllers.shaper_families",
         "controllers.reference", "controllers.pd", "controllers.ppf", "controllers.rls",
         "controllers.rls_filters", "controllers.rls_roots", "controllers.pairing",
         "controllers.estimator", "controllers.srivc", "controllers.srivc_kernels",
         "controllers.rls_params", "controllers.validation", "controllers.monitor")
HEAVY = ("numba", "scipy", "rclpy", "mcap", "matplotlib")


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    modules = sorted(m for m in graph.modules if m.split(".")[0] in PACKAGES)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.find_modules_directly_imported_by(v)):
            if w.split(".")[0] not in PACKAGES:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(10000)
    for m in modules:
        if m not in index:
            visit(m)
    return found


def test_import_linter_contracts_are_kept() -> None:
    lint_imports = Path(sys.executable).parent / "lint-imports"
    out = subprocess.run([str(lint_imports), "--no-cache"], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "3 kept, 0 broken" in out.stdout


def test_no_module_level_import_cycle_in_the_three_packages() -> None:
    graph = grimp.build_graph(*PACKAGES)
    assert len([m for m in graph.modules if m.startswith("controllers.")]) > 10
    assert _cycles(graph) == []


def test_cycle_finder_finds_a_planted_cycle() -> None:
    """The check above can fail: two modules importing each other are a cycle."""
    graph = grimp.ImportGraph()
    for m in ("controllers.a", "controllers.b", "controllers.c"):
        graph.add_module(m)
    graph.add_import(importer="controllers.a", imported="controllers.b")
    graph.add_import(importer="controllers.b", imported="controllers.a")
    graph.add_import(importer="controllers.c", imported="controllers.a")
    assert _cycles(graph) == [["controllers.a", "controllers.b"]]


@pytest.mark.parametrize("path", NODE_MODULES, ids=[p.name for p in NODE_MODULES])
def test_node_modules_are_thin(path: Path) -> None:
    from flexarm_ros.runs.graph import NODE_TOPICS

    assert {p.stem for p in NODE_MODULES} == set(NODE_TOPICS)     # every node, found
    lines = len(path.read_text().splitlines())
    assert lines <= 150, f"{path}: {lines} lines"


def _imported_after(code: str) -> set[str]:
    script = f"import sys; {code}; import json; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                         text=True, timeout=120, check=True)
    return set(json.loads(out.stdout.splitlines()[-1]))


def test_the_cores_and_the_model_run_without_ros() -> None:
    modules = _imported_after("; ".join(f"import {m}" for m in CORES)
                              + "; import flexarm_ros.model.plant_io")
    assert "controllers.rls" in modules
    assert not {m for m in modules if m.split(".")[0] in ("rclpy", "sensor_msgs", "std_msgs")}


@pytest.mark.parametrize("argv", [["--help"], ["shaper", "zv", "--freq", "1.7", "--json"]],
                         ids=["help", "shaper"])
def test_a_light_command_starts_without_the_heavy_packages(argv: list[str]) -> None:
    code = ("from flexarm_ros.commands.cli import main\ntry:\n    main("
            f"{argv!r})\nexcept SystemExit:\n    pass")
    script = f"import sys, json\nexec({code!r})\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                         text=True, timeout=120, check=True)
    modules = set(json.loads(out.stdout.splitlines()[-1]))
    assert "flexarm_ros.commands.cli" in modules
    assert not {m.split(".")[0] for m in modules} & set(HEAVY)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("layout", [[], ["--grouped"]], ids=["six", "grouped"])
def test_a_run_with_node_processes_loads_no_numba_in_the_command(
        tmp_path: Path, layout: list[str]) -> None:
    """``flexarm run`` validates the configuration (the FE model, the shaper, eq. 52 of
    the PPF) and then only orchestrates: the kernels run in the nodes, forked from the
    zygote, which has loaded them. So the command's own process never imports numba
    (0.3 s of CPU a command here), whatever its layout but in process; the parameters
    and designs it validates live apart from the kernels (``controllers.pd_params``,
    ``ppf_design``, ``reference_params``, ``flexarm_ros.model.plant_model``). The run
    itself is whole: its bag holds every sample."""
    argv = ["run", "pd_appf", "--duration", "0.3", "--bag-dir", str(tmp_path), "--json",
            *layout]
    code = ("import contextlib, io, json, sys\n"
            "from flexarm_ros.commands.cli import main\n"
            "out = io.StringIO()\n"
            "with contextlib.redirect_stdout(out):\n"
            "    try:\n"
            f"        status = main({argv!r})\n"
            "    except SystemExit as exc:\n"
            "        status = exc.code\n"
            "print(json.dumps({'status': status, 'run': json.loads(out.getvalue()),\n"
            "                  'modules': sorted(sys.modules)}))")
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                         text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout.splitlines()[-1])
    assert got["status"] in (0, None) and got["run"]["status"] == 0, got["run"]
    assert got["run"]["layout"] == ("grouped" if layout else "processes")
    assert got["run"]["steps"] == 300
    modules = set(got["modules"])
    assert "flexarm_ros.runs.orchestrator" in modules and "scipy" in modules
    assert not {m for m in modules if m.split(".")[0] in ("numba", "llvmlite")}


def test_what_a_run_imports_is_already_compiled_to_bytecode() -> None:
    """Every module of the venv that an in-process run imports has up-to-date bytecode on
    disk, so that no process compiles it again. These machines and their CI set
    PYTHONDONTWRITEBYTECODE, so Python never writes it itself; make's install must (uv's
    --compile-bytecode; ``make kernels`` compiles the repository's own modules). Without
    it numba, scipy and rclpy were compiled from source in every process: 2.56 s to an
    in-process run's first sample against 1.00 s (benchmarks/results.md, "Whole
    commands"). The repository's own are left out: an edit makes them stale until the
    next ``make``, which is no fault of the install."""
    script = ("import json, sys\n"
              "import flexarm_ros.runs.orchestrator, plant_node.plant_node\n"
              "import controllers.pd_node, controllers.ppf_node, controllers.rls_node\n"
              "import controllers.shaper_node, flexarm_ros.bag.recorder_node\n"
              "print(json.dumps(sorted({m.__file__ for m in list(sys.modules.values())\n"
              "    if (getattr(m, '__file__', None) or '').endswith('.py')})))")
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                         text=True, timeout=120, check=True,
                         env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    venv = Path(sys.prefix).resolve()
    files = [Path(f).resolve() for f in json.loads(out.stdout.splitlines()[-1])]
    files = [f for f in files if f.is_relative_to(venv)]
    assert len(files) > 200, len(files)       # numpy, scipy, numba, rclpy: 503 here
    missing = []
    for f in files:
        pyc = Path(importlib.util.cache_from_source(str(f)))
        head = pyc.read_bytes()[:16] if pyc.exists() else b""
        flags = int.from_bytes(head[4:8], "little") if len(head) == 16 else None
        # a timestamp pyc names its source's mtime; a hash-based one (flags bit 0) its hash
        if flags is None or (flags == 0 and int.from_bytes(head[8:12], "little")
                             != int(f.stat().st_mtime) & 0xFFFFFFFF):
            missing.append(str(f))
    assert not missing, f"{len(missing)} of {len(files)} without bytecode, e.g. {missing[:5]}"
