"""The compute benchmark's ceilings are arithmetic on measured seconds: checked here on cases worked by hand."""

from __future__ import annotations

import pytest

from bench.bench_compute import best_ratio, bound_ratio


def test_best_ratio_is_the_tasks_over_the_longest_first_makespan():
    assert best_ratio([1.0, 1.0, 1.0], 2) == pytest.approx(1.5)  # the 3-type habitat on 2 cores
    assert best_ratio([2.0, 1.0, 1.0], 2) == pytest.approx(2.0)
    assert best_ratio([1.0] * 8, 2) == pytest.approx(2.0)
    assert best_ratio([1.0] * 8, 16) == pytest.approx(8.0)  # never more workers than tasks


def test_bound_ratio_keeps_what_is_not_a_task_serial_and_slows_the_tasks_as_the_machine_does():
    # 2 s of start-up and plot, 8 tasks of 2.5 s on 2 cores: 22 / (2 + 10) on perfect cores
    assert bound_ratio(22.0, [2.5] * 8, 2, 2.0) == pytest.approx(22.0 / 12.0)
    # the machine gives two processes 1.6x one: each task takes 2 / 1.6 as long
    assert bound_ratio(22.0, [2.5] * 8, 2, 1.6) == pytest.approx(22.0 / (2.0 + 10.0 * 1.25))
    # three equal solves: the third runs alone after the first two
    assert bound_ratio(10.0, [3.0] * 3, 2, 2.0) == pytest.approx(10.0 / (1.0 + 6.0))
    # one worker: serial
    assert bound_ratio(10.0, [3.0] * 3, 1, 1.0) == pytest.approx(1.0)
