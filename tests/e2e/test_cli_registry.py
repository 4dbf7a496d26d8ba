"""The CLI is generated from the procedure registry: one declaration per procedure.

Every registered config field has its option, every option's default is the dataclass
default, the options of the hand-written parser that preceded the registry are all still
there, and ``analyze``, ``characterize`` and the report find the procedures in the registry.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
from pathlib import Path
from typing import Any

import pytest

from labgyro import cli
from labgyro.cli import config_kwargs
from procedures import (
    ALL_STEPS,
    CharacterizeConfig,
    config_params,
    get_procedure,
    registered_procedures,
)

ROOT = Path(__file__).resolve().parents[2]

#: ``labgyro run NAME`` options before the registry (flags may be added, never removed).
BEFORE = {
    "characterize": "--device --json --out --overwrite --quiet --rate-dwell-s --seed --sim "
    "--station --steps --zero-rate-s",
    "rate-table": "--accel-dps2 --bandwidth-hz --circular-vpk --device --drive --drive-vpp "
    "--dual --dwell-s --json --max-rate-dps --mismatch-hz --no-agc --orbit --out --overwrite "
    "--quiet --rates --resume --seed --sim --station --step-dps --vdc",
    "ringdown": "--device --drive-vpp --json --mode --out --overwrite --quiet --record-taus "
    "--repeats --seed --sim --station --vdc",
    "softening": "--device --drive-vpp --json --max-fraction --out --overwrite --quiet --seed "
    "--sim --station --steps --vdc-min",
    "spectrum": "--current-gain --device --drive-vpp --f0-hz --harmonics --json --mode --out "
    "--overwrite --quiet --rbw-hz --seed --sim --station --target-gap-fraction",
    "match-modes": "--avg-tc --current-gain --device --json --max-iterations --out --overwrite "
    "--probe-vpk --quiet --seed --sim --station --tolerance-linewidths",
    "sweep": "--center-hz --current-gain --device --drive-vpp --json --mode --out --overwrite "
    "--points --q-guess --quiet --seed --sim --span-linewidths --station --vdc",
    "thermal": "--device --dwell-min --json --no-cool-down --out --overwrite --q-state --quiet "
    "--reach-timeout-min --resume --seed --settle --settle-drift-ppm-per-min --sim --station "
    "--temperature-source --temps --watchdog-s",
    "three-omega": "--current-gain --device --drive-vpp --json --modes --out --overwrite "
    "--points --q-guess --quiet --seed --sim --station --target-gap-fraction",
    "track": "--bandwidth-hz --device --drive-vpp --dual --duration-s --json --no-agc --out "
    "--overwrite --quiet --seed --sim --station --vdc",
    "zero-rate": "--bandwidth-hz --device --drive-vpp --duration-s --json --out --overwrite "
    "--quiet --rate-hz --scale-factor --seed --sim --sim-noise --station",
}
PROCEDURES = [s.name for s in registered_procedures()]


def _subparser(*path: str) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = cli._parser()
    for name in path:
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        p = sub.choices[name]
    return p


def _options(p: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in p._actions for s in a.option_strings if s not in ("-h", "--help")}


def test_the_registry_holds_the_procedures_of_the_cli() -> None:
    assert set(PROCEDURES) == set(BEFORE) - {"characterize"}
    assert set(ALL_STEPS) <= set(PROCEDURES)
    for spec in registered_procedures():
        assert get_procedure(spec.name) is spec
        assert dataclasses.is_dataclass(spec.config) and callable(spec.run)
        assert "hf2" in spec.instruments and spec.summary and spec.help
    with pytest.raises(KeyError, match="known: sweep"):
        get_procedure("no-such-procedure")


@pytest.mark.parametrize("name", [*PROCEDURES, "characterize"])
def test_the_options_of_before_are_all_there(name: str) -> None:
    path = ("characterize",) if name == "characterize" else ("run", name)
    assert set(BEFORE[name].split()) <= set(_options(_subparser(*path)))


@pytest.mark.parametrize("name", [*PROCEDURES, "characterize"])
def test_every_config_field_has_an_option_whose_default_is_the_dataclass_default(
    name: str,
) -> None:
    config = CharacterizeConfig if name == "characterize" else get_procedure(name).config
    path = ("characterize",) if name == "characterize" else ("run", name)
    parser = _subparser(*path)
    options = _options(parser)
    declared = {cp.name for cp in config_params(config)}
    assert declared == {f.name for f in dataclasses.fields(config)}, "fields without param()"
    for cp in config_params(config):
        action = options[cp.param.flag]
        assert action.dest == cp.param.dest
        if cp.param.choices is not None:
            assert list(action.choices or ()) == list(cp.param.choices)
        if cp.required:
            continue
        default: Any = action.default
        if default is None:  # not given: the field keeps its default
            continue
        if cp.kind is bool:
            assert default is False and cp.default is cp.param.negate
        elif cp.multiple:
            assert tuple(default) == cp.default
        else:
            scale = cp.param.scale
            assert (default * scale if scale != 1.0 else default) == cp.default
    # nothing given: the config the CLI builds is the dataclass's default one
    args = parser.parse_args(["--sim", "--device", "cantilever-1"])
    built = config(**config_kwargs(args, config))
    multi = name in ("thermal", "characterize")  # --device once per die
    device = {"devices": ("cantilever-1",)} if multi else {"device": "cantilever-1"}
    assert built == config(**device)


def test_options_set_the_fields() -> None:
    p = _subparser("run", "thermal")
    argv = "--sim --device a --device b --temps 22,30 40 --dwell-min 2 --watchdog-s 0"
    args = p.parse_args([*argv.split(), "--no-cool-down", "--q-state", "initial"])
    kw = config_kwargs(args, get_procedure("thermal").config)
    assert kw["devices"] == ("a", "b") and kw["temps_c"] == (22.0, 30.0, 40.0)
    assert kw["dwell_s"] == 120.0 and kw["watchdog_s"] is None
    assert kw["cool_down"] is False and kw["q_state"] == "initial"
    args = _subparser("run", "spectrum").parse_args(
        ["--sim", "--device", "x", "--harmonics", "1", "3"]
    )
    assert config_kwargs(args, get_procedure("spectrum").config)["harmonics"] == (1, 3)


def test_help_shows_the_dataclass_defaults_and_results(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["run", "sweep", "--help"])
    out = capsys.readouterr().out
    assert "(default: 0.02)" in out and "(default: 201)" in out
    assert "results (JSON keys): f0_hz [Hz]" in out


def test_analyze_and_the_report_use_the_registry() -> None:
    from labgyro.report import ANY_PROCEDURE, PLOTTERS, recognise_procedure

    assert recognise_procedure("sweep") is get_procedure("sweep")
    assert recognise_procedure("no-such") is None
    for key in PLOTTERS:
        assert key == ANY_PROCEDURE or recognise_procedure(key) is not None, key


def test_no_function_of_the_cli_package_is_longer_than_80_lines() -> None:
    long = []
    for path in sorted((ROOT / "labgyro" / "cli").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef):
                body = node.body
                if isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                    body = body[1:]
                n = (body[-1].end_lineno or 0) - body[0].lineno + 1
                if n > 80:
                    long.append(f"{path.name}:{node.name} ({n} lines)")
    assert not long, long
