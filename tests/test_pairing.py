"""The RLS node's pairing: every sample once, in stamp order, whatever the arrival order."""

from __future__ import annotations

import random

from controllers.pairing import MAX_PENDING, InOrderPairs, SampleGaps

MS = 1_000_000


def _messages(n: int) -> list[tuple[int, int, float]]:
    """(side, ns, value): sample k's torque is k, its voltage -k."""
    out = []
    for k in range(n):
        out += [(0, k * MS, float(k)), (1, k * MS, -float(k))]
    return out


def _feed(pairs: InOrderPairs, messages: list[tuple[int, int, float]]) -> list:
    out = []
    for side, ns, value in messages:
        out += pairs.add(side, ns, value)
    return out


def test_in_order_messages_pair_at_once() -> None:
    p = InOrderPairs()
    assert p.add(0, 0, 1.0) == []
    assert p.add(1, 0, 2.0) == [(0, 1.0, 2.0)]
    assert _feed(p, _messages(50)[2:]) == [(k * MS, float(k), -float(k)) for k in range(1, 50)]
    assert (p.lost, p.late) == (0, 0)


def test_reordered_messages_come_out_as_if_in_order() -> None:
    msgs = _messages(400)
    rng = random.Random(4)
    # after sample 0, each sensor voltage is delayed by up to 8 samples (one topic
    # retransmitted): it may come after the hub states and voltages of newer samples
    shuffled = sorted(msgs[2:], key=lambda m: m[1] + m[0] * rng.uniform(0, 8) * MS)
    assert shuffled != msgs[2:]
    p = InOrderPairs(window=20)
    released = _feed(p, msgs[:2] + shuffled)
    assert released == [(k * MS, float(k), -float(k)) for k in range(400)]
    assert (p.lost, p.late) == (0, 0)


def test_a_sample_that_never_completes_is_given_up_after_the_window_and_counted() -> None:
    msgs = [m for m in _messages(100) if m[:2] != (1, 30 * MS)]   # voltage of sample 30 lost
    p = InOrderPairs(window=5)
    released = []
    for side, ns, value in msgs:
        out = p.add(side, ns, value)
        released += out
        if ns == 34 * MS and side == 1:         # 31..34 complete: still waiting for 30
            assert released[-1][0] == 29 * MS
    assert [r[0] // MS for r in released] == [k for k in range(100) if k != 30]
    assert p.lost == 1
    # the missing voltage arriving now is too late: 31.. went on already
    assert p.add(1, 30 * MS, -30.0) == []
    assert p.late == 1


def test_samples_before_the_first_pair_are_not_counted_as_lost() -> None:
    p = InOrderPairs()
    # the hub state matched three samples before the sensor voltage did
    for k in range(3):
        assert p.add(0, k * MS, float(k)) == []
    assert p.add(0, 3 * MS, 3.0) == []
    assert p.add(1, 3 * MS, -3.0) == [(3 * MS, 3.0, -3.0)]
    assert p.lost == 0


def test_a_silent_topic_does_not_grow_memory_without_bound() -> None:
    p = InOrderPairs()
    _feed(p, _messages(2))
    for k in range(2, 2 + 3 * MAX_PENDING):
        p.add(0, k * MS, float(k))                 # the sensor voltage stopped
    assert len(p._pending[0]) <= MAX_PENDING
    assert p.lost == 2 * MAX_PENDING


def test_a_gap_on_the_sample_grid_counts_the_missing_samples() -> None:
    gaps = SampleGaps(1000.0)
    assert [gaps.gap(k * 1_000_000) for k in (0, 1, 2, 5, 6)] == [0, 0, 0, 2, 0]
    assert gaps.on_grid


def test_a_grid_of_rounded_stamps_is_a_grid_and_one_clock_read_is_not() -> None:
    """The plant's stamps t0 + round(k * 1e9 / rate) are 1 ns off whole periods at 300
    Hz: still a grid. A stamp 2 us off (a clock read when a timer fired) is not."""
    from flexarm_ros.ros.messages import stamp_ns

    t0 = 1_797_646_887_690_674_525
    gaps = SampleGaps(300.0)
    assert [gaps.gap(t0 + stamp_ns(k, 300.0)) for k in (0, 1, 2, 3, 7, 8)] == [0] * 4 + [3, 0]
    assert gaps.on_grid
    assert gaps.gap(t0 + stamp_ns(9, 300.0) + 2_000) == 0
    assert not gaps.on_grid


def test_jittered_wall_clock_stamps_are_not_losses() -> None:
    """A driver whose timer fired 1.2 ms late, then on time: 3.2 ms then 0.8 ms apart at
    500 Hz. Neither is a whole number of periods, so nothing was lost."""
    gaps = SampleGaps(500.0)
    stamps = [0, 2_000_000, 5_200_000, 6_000_000, 8_000_000]
    assert [gaps.gap(ns) for ns in stamps] == [0, 0, 0, 0, 0]
    assert not gaps.on_grid                   # a clock: rls_node counts no gap from it
    assert gaps.gap(12_050_000) == 1          # 4.05 ms: two periods, one sample lost
