"""The two recipes of docs/architecture.md, each proven by adding a toy one.

*Add a procedure*: a config dataclass whose fields carry :func:`procedures.param`, a run
function composed of :mod:`procedures.blocks`, one :class:`procedures.ProcedureSpec`
registration. Nothing else: the test below adds a toy procedure that way (in this file
only) and finds it in ``labgyro run``, its ``--help`` (flags, units, defaults from the
dataclass), a run on the simulated bench with ``--json``, and the report's recognition.

*Add an instrument* is proven by ``tests/labgyro/test_station.py::
test_an_instrument_is_one_registration_and_its_section`` (a toy driver, its section model,
one :func:`labgyro.station.register_instrument`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pytest

from labgyro.cli import main
from labgyro.report import recognise_procedure
from labgyro.run import Result, read_run
from labgyro.station import Station
from procedures import (
    ProcedureSpec,
    param,
    register_procedure,
    unregister_procedure,
)
from procedures.blocks import (
    Progress,
    capacitance_from_1w,
    configure_detection,
    open_run,
    wiring_probe,
)


# ----------------------------------------------------------------------- the toy procedure
@dataclass(frozen=True)
class ToyCapacitanceConfig:
    """Port capacitance from the 1ω feedthrough current, far below the resonance."""

    device: str = field(metadata=param("--device", "", "catalog device id"))
    drive_vpp: float = field(default=0.2, metadata=param("--drive-vpp", "V", "AC drive at the die"))
    freq_fraction: float = field(
        default=0.3, metadata=param("--freq-fraction", "", "drive frequency / the mode's f0")
    )
    current_gain_v_per_a: float = field(
        default=1e6, metadata=param("--current-gain", "V/A", "HF2TA transimpedance")
    )


@dataclass(frozen=True)
class ToyOutcome:
    path: Path
    results: dict[str, Result]


def run_toy_capacitance(
    station: Station,
    cfg: ToyCapacitanceConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> ToyOutcome:
    """prepare (probe, interlock) -> execute (drive, settle, read the 1ω current) -> results."""
    probe = wiring_probe(station, cfg.device, "bottom", harmonic=1, divisor=1, feedthrough=False)
    assert probe is not None
    vac = cfg.drive_vpp / 2.0
    station.check_drive(cfg.device, vdc_v=0.0, vac_pk_v=vac)  # before anything is touched
    f_hz = cfg.freq_fraction * station.device_spec(cfg.device).mode("drive").f0_hz
    with open_run(station, "toy-capacitance", cfg.device, asdict(cfg), out_path, overwrite) as run:
        gain = configure_detection(station, probe, cfg.current_gain_v_per_a)
        hf2 = station.hf2
        hf2.configure_demod(probe.demod, input=probe.input, osc=probe.osc, tc_s=1e-3, rate_hz=1e3)
        hf2.set_oscillator(probe.osc, f_hz)
        station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=vac)
        station.clock.sleep(0.05)  # 50 filter time constants
        s = hf2.demod_sample(probe.demod)
        station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, on=False)
        cp = capacitance_from_1w(complex(s.x_v, s.y_v), f_hz, vac, gain)
        results = {"port_capacitance_f": Result(cp, "F"), "freq_hz": Result(f_hz, "Hz")}
        run.write_results(results)
    if progress is not None:
        progress(1.0, f"Cp = {cp:.4g} F")
    return ToyOutcome(Path(out_path), run.results)


TOY = ProcedureSpec(
    name="toy-capacitance",
    config=ToyCapacitanceConfig,
    run=run_toy_capacitance,
    summary={"port_capacitance_f": "F"},
    help="toy: port capacitance from the 1ω feedthrough",
)


@pytest.fixture
def toy_registered() -> Iterator[ProcedureSpec]:
    register_procedure(TOY)
    try:
        yield TOY
    finally:
        unregister_procedure(TOY.name)


# ------------------------------------------------------------------------------- the proof
def test_a_new_procedure_is_one_config_one_run_one_registration(
    toy_registered: ProcedureSpec,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as help_exit:
        main(["run", "toy-capacitance", "--help"])
    assert help_exit.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--device", "--drive-vpp", "--freq-fraction", "--current-gain", "--sim"):
        assert flag in text
    assert "0.3" in text and "0.2" in text  # the defaults, written once in the dataclass

    out = tmp_path / "toy.h5"
    code = main(
        ["run", "toy-capacitance", "--sim", "--device", "cantilever-1", "--out", str(out),
         "--json", "--quiet", "--freq-fraction", "0.25"]
    )  # fmt: skip
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["procedure"] == "toy-capacitance"
    cp = result["port_capacitance_f"]
    # the simulated die's port capacitance (Cp + C0 of the catalog, 3.5 pF): the toy measured
    # it through the real driver, the HF2TA and the simulated current
    assert math.isclose(cp, 3.5e-12, rel_tol=0.05), cp
    rf = read_run(out)
    assert rf.status == "completed" and rf.procedure == "toy-capacitance"
    assert rf.settings["freq_fraction"] == 0.25
    assert recognise_procedure(rf.procedure) is toy_registered


def test_an_unknown_procedure_is_refused_with_the_known_ones(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "toy-capacitance", "--sim", "--device", "cantilever-1"])
    assert exc.value.code == 2
    assert "toy-capacitance" in capsys.readouterr().err
