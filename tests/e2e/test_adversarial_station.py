"""Hostile station files are refused with one StationConfigError (CLI exit 3), fast, before
anything connects: control characters, alias bombs, huge files, deep nesting, command
templates with attribute access or width bombs; hypothesis fuzzes the rest."""

from __future__ import annotations

import contextlib
import io
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from labgyro.core import StationConfigError
from labgyro.station import load_station_config

REPO_ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = (REPO_ROOT / "examples" / "stations" / "bench.example.yaml").read_text(encoding="utf-8")
FREERUN = 'freerun: "FREERUN F{rate:.6f}"'

ALIAS_BOMB = "\n".join(
    ["name: bomb", "a: &a [x, x, x, x, x, x, x, x, x, x]"]
    + [f"{chr(98 + k)}: &{chr(98 + k)} [*{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}, "
       f"*{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}, "
       f"*{chr(97 + k)}, *{chr(97 + k)}]" for k in range(8)]
)  # fmt: skip

CASES = {
    "nul byte": EXAMPLE.replace("name: lab-b203", "name: lab\x00b203"),
    "esc byte": EXAMPLE.replace("name: lab-b203", "name: lab\x1b[31mb203"),
    "alias bomb": ALIAS_BOMB,
    "deep nesting": "name: " + "[" * 200 + "]" * 200,
    "width bomb": EXAMPLE.replace(FREERUN, 'freerun: "FREERUN F{rate:999999999.6f}"'),
    "precision bomb": EXAMPLE.replace(FREERUN, 'freerun: "FREERUN F{rate:.999999999f}"'),
    "attribute access": EXAMPLE.replace(FREERUN, 'freerun: "F{rate.__class__.__mro__}"'),
    "index access": EXAMPLE.replace(FREERUN, 'freerun: "F{rate[0]}"'),
    "positional field": EXAMPLE.replace(FREERUN, 'freerun: "F{0}"'),
    "conversion": EXAMPLE.replace(FREERUN, 'freerun: "F{rate!r}"'),
    "nested field": EXAMPLE.replace(FREERUN, 'freerun: "F{rate:{rate}}"'),
    "python tag": EXAMPLE.replace("name: lab-b203", "name: !!python/object/apply:os.getcwd []"),
}


def test_the_example_still_loads(tmp_path: Path) -> None:
    path = tmp_path / "ok.yaml"
    path.write_text(EXAMPLE, encoding="utf-8")
    cfg = load_station_config(path)
    assert cfg.name == "lab-b203"


@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_station_file_refused_fast(tmp_path: Path, case: str) -> None:
    path = tmp_path / "hostile.yaml"
    path.write_text(CASES[case], encoding="utf-8")
    t0 = time.monotonic()
    with pytest.raises(StationConfigError) as info:
        load_station_config(path)
    assert time.monotonic() - t0 < 2.0
    assert str(path) in str(info.value)


def test_huge_station_file_refused_without_reading_it(tmp_path: Path) -> None:
    path = tmp_path / "huge.yaml"
    with path.open("w", encoding="utf-8") as f:
        f.write("name: x\n")
        f.write(("# " + "x" * 1000 + "\n") * 5_000)  # 5 MB of comment lines
    t0 = time.monotonic()
    with pytest.raises(StationConfigError, match="larger than"):
        load_station_config(path)
    assert time.monotonic() - t0 < 2.0


def test_hostile_file_refused_by_the_cli_in_one_line(tmp_path: Path) -> None:
    from labgyro.cli import main

    path = tmp_path / "esc.yaml"
    path.write_text(CASES["esc byte"], encoding="utf-8")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["run", "sweep", "--station", str(path), "--device", "cantilever-1",
                   "--out", str(tmp_path / "x.h5")])  # fmt: skip
    assert rc == 3
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and "control character U+001B" in lines[0], lines
    assert not (tmp_path / "x.h5").exists()


@settings(
    max_examples=60, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.text(max_size=400))
def test_fuzzed_station_text_is_loaded_or_refused(tmp_path: Path, text: str) -> None:
    path = tmp_path / "fuzz.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with contextlib.suppress(StationConfigError):
        load_station_config(path)


@settings(
    max_examples=60, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.text(alphabet=st.characters(codec="utf-8"), max_size=40))
def test_fuzzed_freerun_template_is_loaded_or_refused(tmp_path: Path, template: str) -> None:
    path = tmp_path / "fuzz.yaml"
    quoted = template.replace("\\", "\\\\").replace('"', '\\"')
    path.write_text(EXAMPLE.replace(FREERUN, f'freerun: "{quoted}"'), encoding="utf-8")
    try:
        cfg = load_station_config(path)
    except StationConfigError:
        return
    commands = cfg.instruments.soloist.commands if cfg.instruments.soloist else None
    if commands is not None and commands.freerun is not None:
        assert len(commands.freerun.format(rate=-1500.0)) < 1000  # no memory bomb got through


# --------------------------------------------------------------------------- refuse before touching

DUPLICATE_DIE = EXAMPLE.replace(
    "wiring:\n", "wiring:\n  - device: cantilever-1\n    drive_output: 0\n    sense_input: 1\n", 1
)


@pytest.fixture()
def connections(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every attempt to open an instrument of a station file (refused, recorded)."""
    from labgyro.station import Station

    calls: list[str] = []

    def record(*args: object, **kwargs: object) -> None:
        calls.append("open_instruments")
        raise AssertionError("an instrument was opened")

    monkeypatch.setattr(Station, "open_instruments", staticmethod(record))
    return calls


@pytest.mark.parametrize(
    ("station_text", "extra", "needle"),
    [
        (DUPLICATE_DIE, [], "already wired"),
        (EXAMPLE, ["--vdc", "1000"], "exceeds its limit"),
        (EXAMPLE, ["--vdc", "2", "--drive-vpp", "5000"], "exceeds its limit"),
        (EXAMPLE.replace("device: cantilever-1", "device: crab-leg-2"), [], "not on this station"),
        (EXAMPLE, ["--center-hz", "nan"], "not finite"),
        (EXAMPLE, ["--current-gain", "3"], "must be one of"),
    ],
    ids=["duplicate-die", "vdc-limit", "vpp-limit", "not-wired", "nan", "gain"],
)
def test_refused_before_any_connection(
    tmp_path: Path, connections: list[str], station_text: str, extra: list[str], needle: str
) -> None:
    from labgyro.cli import main

    path = tmp_path / "bench.yaml"
    path.write_text(station_text, encoding="utf-8")
    out = tmp_path / "never.h5"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["run", "sweep", "--station", str(path), "--device", "cantilever-1",
                   "--out", str(out), "--quiet", *extra])  # fmt: skip
    assert rc == 3, err.getvalue()
    assert needle in err.getvalue()
    assert connections == []  # zero connections
    assert not out.exists()
