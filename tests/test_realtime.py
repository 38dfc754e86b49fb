"""Real-time hygiene: the report says what the process got; the collector stays out of ticks."""

from __future__ import annotations

import gc

from balancebot.core.profiles import RealtimeSection
from balancebot.runtime.realtime import Realtime


def test_the_collector_is_frozen_and_runs_only_between_ticks() -> None:
    calls = []
    gc.callbacks.append(lambda phase, info: calls.append((phase, info["generation"])))
    try:
        with Realtime(RealtimeSection(priority=0, gc_every_ticks=5)) as rt:
            assert not gc.isenabled()
            assert gc.get_freeze_count() > 0
            calls.clear()
            garbage = []
            for k in range(20):
                garbage.append([[k] * 10 for _ in range(200)])  # would trigger the collector
                assert all(phase == "stop" or gen == 0 for phase, gen in calls)
                before = len(calls)
                rt.between_ticks()
                collected = len(calls) > before
                assert collected == ((k + 1) % 5 == 0)
        assert gc.isenabled()
    finally:
        gc.callbacks.pop()


def test_the_report_says_why_there_is_no_real_time_scheduling() -> None:
    with Realtime(RealtimeSection(priority=0)) as rt:
        assert rt.report.scheduler == "normal: realtime.priority = 0"
        assert not rt.report.realtime
        assert rt.report.memory_locked.startswith(("locked", "not locked"))


def test_fifo_is_requested_and_reported_either_way() -> None:
    with Realtime(RealtimeSection(priority=10)) as rt:
        scheduler = rt.report.scheduler
    assert scheduler == "SCHED_FIFO 10" or scheduler.startswith("normal: SCHED_FIFO 10 refused")
