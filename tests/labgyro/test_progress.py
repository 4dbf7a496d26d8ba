"""Progress on stderr: wall-time ETA (lab time beside), bar in a terminal, plain lines, quiet."""

from __future__ import annotations

import io

from labgyro import SimClock
from labgyro.core import ProgressReporter, format_duration


def test_format_duration() -> None:
    assert format_duration(75) == "1:15"
    assert format_duration(4000) == "1:06:40"
    assert format_duration(float("nan")) == "?"


def test_plain_lines_carry_the_lab_time_eta_and_the_step() -> None:
    clock = SimClock()
    out = io.StringIO()
    p = ProgressReporter(clock, stream=out, tty=False)
    p(0.0, "plateau 22 °C: heating")
    clock.sleep(3600.0)  # an hour of lab time for a quarter of the protocol
    p(0.25, "plateau 40 °C: dwell, f0 40195.2 Hz")
    p(0.26, "plateau 40 °C: dwell, f0 40195.1 Hz")  # < 10 % and same step: no line
    p(1.0, "done")
    lines = out.getvalue().splitlines()
    assert len(lines) == 3
    assert "ETA in 0:00 wall time" in lines[1]  # the simulated hour took no wall time
    assert "(lab 1:00:00 elapsed, 3:00:00 to go)" in lines[1]
    assert "40195.2" in lines[1]
    assert lines[2].startswith("[100.0 %]")


def test_terminal_bar_redraws_one_line() -> None:
    clock = SimClock()
    out = io.StringIO()
    p = ProgressReporter(clock, stream=out, tty=True)
    p(0.0, "start")
    clock.sleep(10.0)
    p(0.5, "half")
    p(1.0, "end")
    text = out.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and text.count("\n") == 1
    assert "[############------------]  50.0 %" in text


def test_quiet_prints_nothing() -> None:
    out = io.StringIO()
    p = ProgressReporter(SimClock(), quiet=True, stream=out, tty=False)
    p(0.5, "x")
    assert out.getvalue() == ""


def test_a_wall_clock_shows_the_wall_eta_alone() -> None:
    from labgyro.core import WallClock

    out = io.StringIO()
    p = ProgressReporter(WallClock(), stream=out, tty=False)
    p(0.5, "half")
    p(1.0, "done")
    lines = out.getvalue().splitlines()
    assert "ETA in 0:00 wall time: half" in lines[0] and "lab" not in lines[0]
    assert "took 0:00 wall time: done" in lines[1]
