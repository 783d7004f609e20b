"""A user's mistake on the command line or given to a node: one line, exit 2.

Each case is what a ROS 2 user tries: a path that is a file or cannot be written, a
duplicated YAML key, an absurd duration, a mistyped ``-p`` name, a missing or broken
``--params-file``, output piped into ``head``. The line must name what is wrong and
what is allowed; no traceback, and no bag left behind.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import PAPER_YAML, REPO

from flexarm_ros.commands.cli import main
from flexarm_ros.model.paths import default_config
from flexarm_ros.runs.processes import child_env


def _one_line(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    status = main(argv)
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert status == 2, err
    assert len(err) == 1, err
    return err[0]


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    path = tmp_path / "a_file"
    path.write_text("not a folder\n")
    return path


@pytest.fixture
def dup_config(tmp_path: Path) -> Path:
    path = tmp_path / "dup.yaml"
    path.write_text(f"base: {PAPER_YAML}\npd:\n  kp: 55.0\n  kd: 45.0\n  kp: 60.0\n")
    return path


def _bad_suite(tmp_path: Path) -> Path:
    """A suite whose second scenario's configuration is refused: nothing runs, not even
    the first (``flexarm suite`` checks every scenario before its first run)."""
    (tmp_path / "bad_pd.yaml").write_text("description: a refused gain\nduration_s: 1.0\n"
                                         "adaptive_ppf: false\noverrides:\n  pd:\n"
                                         "    kp: -5.0\n")
    path = tmp_path / "bad_suite.yaml"
    path.write_text(f"scenarios: [pd, {tmp_path / 'bad_pd.yaml'}]\n")
    return path


# (id, argv with {file} {dup} {tmp} {bad_suite} placeholders, expected text of the line)
CLI_CASES = [
    ("rt-priority-without-realtime", ["run", "pd", "--rt-priority", "10", "--bag-dir", "{tmp}"],
     "--rt-priority and --lock-memory keep a graph to the wall clock; allowed: with --realtime"),
    ("rt-priority-out-of-range", ["run", "pd", "--realtime", "--rt-priority", "99",
                                  "--bag-dir", "{tmp}"],
     "plant_node.rt_priority = 99 is out of range; allowed: >= 0 and <= 98"),
    ("bag-dir-is-a-file", ["run", "pd", "--in-process", "--bag-dir", "{file}"],
     "--bag-dir {file}: is a file; allowed: a folder"),
    ("bag-dir-cannot-be-made", ["run", "pd", "--in-process", "--bag-dir", "/proc/flexarm"],
     "--bag-dir /proc/flexarm: cannot create it"),
    ("bag-dir-read-only", ["run", "pd", "--in-process", "--bag-dir", "/sys"],
     "--bag-dir /sys: cannot write there"),
    ("suite-bag-dir-is-a-file", ["suite", "paper", "--bag-dir", "{file}"],
     "--bag-dir {file}: is a file"),
    ("report-out-is-a-file", ["report", "{tmp}", "--out", "{file}"],
     "--out {file}: is a file"),
    ("sweep-out-is-a-file", ["sweep", "paper_map", "--out", "{file}"],
     "--out {file}: is a file"),
    ("png-cannot-be-written", ["shaper", "sensitivity", "zv", "--png", "/sys/s.png"],
     "--png /sys/s.png: cannot write there"),
    ("png-not-png", ["shaper", "sensitivity", "zv", "--png", "{tmp}/s.txt"],
     "allowed: a file name ending in .png"),
    ("png-is-a-folder", ["shaper", "sensitivity", "zv", "--png", "{tmp}"],
     "is a folder; allowed: a file name ending in .png"),
    ("identify-out-is-a-folder", ["identify", "{tmp}", "--out", "{tmp}"],
     "is a folder; allowed: a file name ending in .yaml"),
    ("duplicate-yaml-key", ["run", "pd", "--in-process", "--config", "{dup}", "--bag-dir",
                            "{tmp}/bags"],
     "key 'kp' given twice; allowed: each key once"),
    ("duration-absurd", ["run", "pd", "--in-process", "--duration", "1e12", "--bag-dir",
                         "{tmp}/bags"], "--duration 1e+12; allowed: > 0 s and at most 86400 s"),
    ("allow-commander-not-a-name", ["run", "pd", "--in-process", "--allow-commander",
                                    "my ctrl", "--bag-dir", "{tmp}/bags"],
     "--allow-commander 'my ctrl': not a node name; allowed: letters, digits and _"),
    ("suite-duration-absurd", ["suite", "paper", "--duration", "1e12", "--bag-dir",
                               "{tmp}/bags"], "at most 86400 s"),
    ("suite-jobs-zero", ["suite", "paper", "--jobs", "0", "--in-process", "--bag-dir",
                         "{tmp}/bags"], "--jobs 0; allowed: 1 or more runs side by side"),
    ("suite-bad-scenario-refused-before-any-run", ["suite", "{bad_suite}", "--in-process",
                                                   "--bag-dir", "{tmp}/bags"],
     "scenario bad_pd: {config}: pd.kp = -5.0 is out of range; allowed: >= 0"),
    ("cpu-latency-negative", ["run", "pd", "--in-process", "--cpu-latency", "-3",
                              "--bag-dir", "{tmp}/bags"],
     "--cpu-latency '-3'; allowed: 0 to 2000000000 (microseconds), off or auto"),
    ("suite-cpu-latency-not-a-number", ["suite", "paper", "--in-process", "--cpu-latency",
                                        "fast", "--bag-dir", "{tmp}/bags"],
     "--cpu-latency 'fast'; allowed: 0 to 2000000000 (microseconds), off or auto"),
    ("max-missed-without-realtime", ["run", "pd", "--in-process", "--max-missed-percent",
                                     "1", "--bag-dir", "{tmp}/bags"],
     "--max-missed-percent 1 without --realtime; allowed: with --realtime only"),
    ("max-missed-negative", ["run", "pd", "--realtime", "--max-missed-percent", "-0.5",
                             "--bag-dir", "{tmp}/bags"],
     "--max-missed-percent -0.5; allowed: 0 to 100"),
    ("max-missed-nan", ["run", "pd", "--realtime", "--max-missed-percent", "nan",
                        "--bag-dir", "{tmp}/bags"], "--max-missed-percent nan; allowed: 0 to 100"),
]


@pytest.mark.parametrize("argv, expected", [c[1:] for c in CLI_CASES],
                         ids=[c[0] for c in CLI_CASES])
def test_cli_mistakes_are_one_line_and_exit_2(capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path, a_file: Path, dup_config: Path,
                                              argv: list[str], expected: str) -> None:
    subs = {"{file}": str(a_file), "{dup}": str(dup_config), "{tmp}": str(tmp_path),
            "{bad_suite}": str(_bad_suite(tmp_path)), "{config}": str(default_config())}

    def fill(text: str) -> str:
        for k, v in subs.items():
            text = text.replace(k, v)
        return text

    line = _one_line(capsys, [fill(a) for a in argv])
    assert fill(expected) in line, line
    assert not list((tmp_path / "bags").glob("*/*.mcap"))            # nothing recorded


@pytest.mark.parametrize("option, value, choices", [
    ("--reader-scheduling", "fast", "'batch', 'normal'"),
    ("--plant-transport", "tcp", "'auto', 'shared-memory', 'udp'")])
def test_an_unknown_choice_on_the_command_line_is_one_line_and_exit_2(
        tmp_path: Path, option: str, value: str, choices: str) -> None:
    """argparse's own refusal, in a process of its own: one line, exit 2, no bag folder."""
    res = subprocess.run([sys.executable, "-m", "flexarm_ros", "run", "pd", option, value,
                          "--bag-dir", str(tmp_path / "bags")],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [
        f"flexarm run: error: argument {option}: invalid choice: '{value}' (choose from "
        f"{choices})"], res.stderr
    assert not (tmp_path / "bags").exists()


def test_the_cases_cover_each_kind() -> None:
    kinds = {c[0].split("-")[0] for c in CLI_CASES}
    assert {"bag", "report", "sweep", "png", "identify", "duplicate", "duration",
            "allow"} <= kinds


def test_output_closed_by_its_reader_is_one_line(tmp_path: Path) -> None:
    """``flexarm bag check BAG | head``: the reader goes away before the output ends."""
    run = subprocess.run([sys.executable, "-m", "flexarm_ros", "run", "pd", "--in-process",
                          "--duration", "0.2", "--bag-dir", str(tmp_path), "--json"],
                         capture_output=True, text=True, timeout=120, cwd=REPO)
    assert run.returncode == 0, run.stderr
    import json

    bag = json.loads(run.stdout)["bag"]
    proc = subprocess.Popen([sys.executable, "-m", "flexarm_ros", "bag", "check", bag],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()                                   # the reader is gone at once
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "broken pipe" in lines[0], err


def _node(tmp_path: Path, *ros_args: str, wait_s: float = 60.0
          ) -> subprocess.CompletedProcess[str]:
    """Start pd_node as ``ros2 run`` would, with ``ros_args``; SIGINT it if it runs."""
    from flexarm_ros.runs.domains import allocate_domain

    with allocate_domain() as lease:
        proc = subprocess.Popen([sys.executable, "-m", "controllers.pd_node", *ros_args],
                                env=child_env(lease.domain_id), cwd=REPO, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            out, err = proc.communicate(timeout=wait_s)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.fixture
def params_files(tmp_path: Path) -> dict[str, Path]:
    files = {"broken": "pd_node:\n  ros__parameters:\n    kp: [1,\n",
             "duplicate": "pd_node:\n  ros__parameters:\n    kp: 60.0\n    kp: 50.0\n",
             "flat": "kp: 60.0\n"}
    out = {}
    for name, text in files.items():
        out[name] = tmp_path / f"{name}.yaml"
        out[name].write_text(text)
    out["missing"] = tmp_path / "missing.yaml"
    return out


NODE_CASES = [
    ("unknown-name", ["-p", "kpp:=60.0"],
     "parameter kpp is not a parameter of pd_node; allowed: batch, command_key_file, config_file"),
    ("missing-params-file", ["--params-file", "{missing}"], "missing.yaml: no such file"),
    ("broken-params-file", ["--params-file", "{broken}"], "YAML syntax error at line 4"),
    ("duplicate-in-params-file", ["--params-file", "{duplicate}"],
     "key 'kp' given twice; allowed: each key once"),
    ("params-file-without-a-node", ["--params-file", "{flat}"],
     "'kp' has no ros__parameters; allowed: NODE: {ros__parameters:"),
    ("unknown-ros-argument", ["--bogus"], "unknown ROS argument ['--bogus']; allowed: ROS 2"),
    ("out-of-range", ["-p", "kp:=-1"], "parameter kp = -1.0 is out of range; allowed: >= 0"),
]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("ros_args, expected", [c[1:] for c in NODE_CASES],
                         ids=[c[0] for c in NODE_CASES])
def test_node_mistakes_are_one_error_line_and_exit_2(tmp_path: Path,
                                                     params_files: dict[str, Path],
                                                     ros_args: list[str],
                                                     expected: str) -> None:
    args = [str(params_files[a[1:-1]]) if a.startswith("{") else a for a in ros_args]
    res = _node(tmp_path, "--ros-args", *args)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr, res.stderr
    errors = [ln for ln in res.stderr.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and expected in errors[0], res.stderr


@pytest.mark.timeout(120)
def test_an_int_is_taken_where_a_float_is_meant(tmp_path: Path) -> None:
    """``-p kp:=60 -p kd:=40``: ROS types them as integers; the node takes 60.0, 40.0."""
    start = time.monotonic()
    res = _node(tmp_path, "--ros-args", "-p", "kp:=60", "-p", "kd:=40", wait_s=8.0)
    assert time.monotonic() - start >= 8.0, res.stderr       # it ran until stopped
    assert res.returncode == 0, res.stderr
    assert "PD Kp = 60, Kd = 40" in res.stderr and "Traceback" not in res.stderr, res.stderr
