"""The test modules that take longest are collected first (``conftest.LONGEST_FIRST``), so
that pytest-xdist's workers take them first and the short ones fill in at the end."""

from __future__ import annotations

import subprocess
import sys

from conftest import LONGEST_FIRST, REPO


def test_every_module_named_longest_first_is_a_test_module() -> None:
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    missing = [name for name in LONGEST_FIRST if not (REPO / "tests" / name).is_file()]
    assert missing == []


def test_the_long_modules_are_collected_first_and_keep_their_own_order() -> None:
    """Collected after a short module, ``test_estimation.py`` and ``test_sweep.py`` come
    first, the sweep's before the estimation's, each module's tests together and in the
    order that module has alone; ``make test`` keeps it (``--no-loadscope-reorder``)."""
    def collect(*modules: str) -> list[str]:
        res = subprocess.run(
            [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
             *(f"tests/{m}" for m in modules)],
            capture_output=True, text=True, timeout=240, cwd=REPO)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
        return [line for line in res.stdout.splitlines() if "::" in line]

    together = collect("test_rls.py", "test_estimation.py", "test_sweep.py")
    modules = [item.split("::")[0].rsplit("/", 1)[-1] for item in together]
    firsts = [m for i, m in enumerate(modules) if i == 0 or modules[i - 1] != m]
    assert firsts == ["test_sweep.py", "test_estimation.py", "test_rls.py"]
    for module in firsts:
        assert [i for i in together if module in i] == collect(module)
    makefile = (REPO / "Makefile").read_text()
    assert "--no-loadscope-reorder" in makefile.split("TESTS_OTHER :=", 1)[1].splitlines()[0]
