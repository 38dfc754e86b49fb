"""The progress bars: one per stage, with the count, the rate and the time left."""

from __future__ import annotations

import io
import re
import time

from rich.console import Console

from balancebot.experiment.progress import stage_bars


def test_each_stage_has_a_bar_with_its_rate_and_time_left() -> None:
    out = io.StringIO()
    console = Console(file=out, width=120, force_terminal=False)
    with stage_bars(console) as progress:
        progress("calibration", 2, 2)
        for done in range(1, 4):
            time.sleep(0.05)
            progress("trials", done, 6)
    text = out.getvalue()
    assert re.search(r"calibration .* 2/2", text)
    trials = next(line for line in text.splitlines() if line.startswith("trials"))
    assert "3/6" in trials
    rate = float(re.search(r"(\d+\.\d+)/s", trials).group(1))
    assert 0.0 < rate < 3 / 0.05  # three trials in at least 0.15 s
    assert re.search(r"left \d+:\d\d:\d\d", trials)
