"""ROS domains per run: exclusive while held, and not handed out again at once."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from flexarm_ros.runs import domains


def test_a_held_domain_is_never_given_twice_and_a_released_one_cools_down() -> None:
    a = domains.allocate_domain()
    b = domains.allocate_domain()
    assert a.domain_id != b.domain_id
    # another process cannot take a held one either (flock, not an in-process table)
    code = ("from flexarm_ros.runs.domains import allocate_domain as a; "
            f"print(sorted({{a().domain_id for _ in range(3)}} & {{{a.domain_id}, "
            f"{b.domain_id}}}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.strip()
    assert out == "[]"
    first = a.domain_id
    a.release()
    c = domains.allocate_domain()         # the released one is cooling down
    assert c.domain_id != first
    b.release()
    c.release()


def test_with_no_cool_down_the_first_free_domain_is_taken(monkeypatch: pytest.MonkeyPatch,
                                                          tmp_path: Path) -> None:
    monkeypatch.setattr(domains, "lock_dir", lambda: tmp_path)   # no other test's domains
    monkeypatch.setattr(domains, "COOL_DOWN_S", 0.0)
    a = domains.allocate_domain()
    first = a.domain_id
    a.release()
    b = domains.allocate_domain()
    assert b.domain_id == first
    b.release()
