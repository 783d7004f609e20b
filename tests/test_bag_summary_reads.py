"""The run summary's quick reads of a bag (the estimates, the flag time, the recorded
span) give what the bag holds by construction, and what a whole read of it gives: a
flag that rises at a chosen sample, one that never rises, a reference (the run's t = 0)
that begins late, no estimator, and a bag cut short (no summary section, read record by
record)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from flexarm_ros.bag.reader import (
    estimator_outcome,
    estimator_outcome_fast,
    hub_span_s,
    read_run,
)
from flexarm_ros.bag.writer import BagWriter
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import encode_joint_state

RATE = 1000.0
T0 = 1_700_000_000_000_000_000


def _bag(directory: Path, seconds: float, flag_at: int | None, estimator: bool = True,
         reference_from: int = 0) -> Path:
    """Hub state every sample, the reference from sample ``reference_from``, and
    estimates (mode_1 = 1 + k/1e4, mode_2 = 10 - k/1e4 Hz) whose flag rises at sample
    ``flag_at``; small chunks, so that the bag has many."""
    w = BagWriter(directory, chunk_bytes=16_384)
    for topic in (c.HUB_STATE, c.REFERENCE, c.ESTIMATES):
        w.add_topic(topic)
    for k in range(round(seconds * RATE)):
        ns = T0 + round(k * 1e9 / RATE)
        w.write(c.HUB_STATE.name, encode_joint_state(ns, ("hub",), (0.0,), (0.0,)), ns)
        if k >= reference_from:
            w.write(c.REFERENCE.name, encode_joint_state(ns, ("hub",), (0.1,)), ns)
        if estimator:
            up = 1.0 if flag_at is not None and k >= flag_at else 0.0
            w.write(c.ESTIMATES.name, encode_joint_state(
                ns, ("mode_1", "mode_2", c.CONVERGED_ENTRY),
                (1.0 + k / 1e4, 10.0 - k / 1e4, up)), ns)
    w.close()
    return directory


@pytest.mark.parametrize("flag_at, reference_from", [(1234, 0), (2999, 0), (None, 0),
                                                     (1500, 200)],
                         ids=["flag", "flag-at-the-end", "no-flag", "late-reference"])
def test_the_quick_read_equals_the_whole_read(tmp_path: Path, flag_at: int | None,
                                              reference_from: int) -> None:
    bag = _bag(tmp_path / "b", 3.0, flag_at, reference_from=reference_from)
    final, flag = estimator_outcome_fast(bag)
    assert final == pytest.approx([1.0 + 2999 / 1e4, 10.0 - 2999 / 1e4], abs=1e-15)
    if flag_at is None:
        assert flag is None
    else:
        assert flag == pytest.approx((flag_at - reference_from) / RATE, abs=1e-12)
    whole_final, whole_flag = estimator_outcome(read_run(bag))
    assert final == whole_final
    if reference_from == 0:          # the whole read counts from the bag's first sample
        assert flag == (None if whole_flag is None else pytest.approx(whole_flag, abs=1e-6))
    assert hub_span_s(bag, RATE) == pytest.approx(3.0, abs=1e-12)


def test_no_estimator_and_a_cut_bag(tmp_path: Path) -> None:
    assert estimator_outcome_fast(_bag(tmp_path / "none", 1.0, None, estimator=False)) == (
        [], None)
    bag = _bag(tmp_path / "cut", 3.0, 700)
    mcap = next(bag.glob("*.mcap"))
    os.truncate(mcap, mcap.stat().st_size * 2 // 3)          # a recorder that died
    final, flag = estimator_outcome_fast(bag)
    assert flag == pytest.approx(0.7, abs=1e-12)
    assert 1.0 < final[0] < 1.0 + 2999 / 1e4                 # the last that survived
    assert 0.0 < hub_span_s(bag, RATE) < 3.0
