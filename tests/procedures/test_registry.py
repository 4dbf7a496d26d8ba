"""The procedure registry resolves a procedure's module on first use, and nobody sees a change.

``get_procedure(name)`` imports that procedure's protocol module only (a report of one run
file needs no other); ``registered_procedures()`` builds every spec, in the declared order.
The specs every user sees (the CLI's parsers, ``labgyro run --help``, ``analyze``,
``characterize``, the campaigns) are compared with ``registry_specs.json``, the description of
each spec as the eager registry (before this change) gave it.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.shared import once_per_session

SNAPSHOT = Path(__file__).with_name("registry_specs.json")

#: Protocol modules a report of a sweep or ring-down file has no use for.
UNNEEDED = (
    "procedures._rate_table",
    "procedures._zero_rate",
    "procedures._thermal",
    "procedures._spectrum",
    "procedures._match_modes",
    "procedures._characterize",
    "procedures._softening",
    "procedures._three_omega",
    "procedures._track",
)


def _name(fn: Any) -> str | None:
    return None if fn is None else f"{fn.__module__}.{fn.__qualname__}"


def describe(spec: Any) -> dict[str, Any]:
    """Everything of ``spec`` a user of the registry sees, as plain JSON."""
    return {
        "name": spec.name,
        "config": _name(spec.config),
        "run": _name(spec.run),
        "analyze": _name(spec.analyze),
        "instruments": sorted(spec.instruments),
        "summary": dict(spec.summary),
        "help": spec.help,
        "description": spec.description,
        "result_groups": list(spec.result_groups),
        "results_of": _name(spec.results_of),
        "params": [
            [
                p.name,
                dataclasses.asdict(p.param),
                p.kind.__name__,
                p.multiple,
                p.nullable,
                "MISSING" if p.required else repr(p.default),
            ]
            for p in spec.params()
        ],
    }


_SPECS_PROBE = """
import json, sys
from tests.procedures.test_registry import describe
import procedures
from procedures import get_procedure, registered_procedures
assert not any(m.startswith("procedures._sweep") for m in sys.modules), "import is eager"
first = [describe(get_procedure(n)) for n in sys.argv[1:]]
print(json.dumps({"first": first, "all": [describe(s) for s in registered_procedures()]}))
"""


def _probe(code: str, *args: str) -> Any:
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, check=True
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_spec_is_the_same_as_the_eager_registry_gave_in_its_order() -> None:
    want = json.loads(SNAPSHOT.read_text(encoding="utf-8"))
    names = [s["name"] for s in want]
    assert names[:3] == ["sweep", "three-omega", "softening"] and len(names) == 10
    # One fresh process asks for each procedure alone, in reverse order, before the list.
    got = _probe(_SPECS_PROBE, *reversed(names))
    assert got["first"] == list(reversed(want))
    assert got["all"] == want  # the declaration order, whatever was resolved first


def test_public_names_resolve_on_first_use_and_are_the_same_objects() -> None:
    import procedures
    from procedures import _rate_table, _thermal

    # 66 names before, and declare_procedure
    assert "declare_procedure" in procedures.__all__ and len(procedures.__all__) == 67
    for name in procedures.__all__:
        assert getattr(procedures, name) is not None, name
    assert procedures.run_rate_table is _rate_table.run_rate_table
    assert procedures.ThermalConfig is _thermal.ThermalConfig
    assert set(procedures.__all__) <= set(dir(procedures))
    with pytest.raises(AttributeError, match="no attribute 'run_nothing'"):
        procedures.run_nothing  # noqa: B018


def test_unknown_procedure_lists_the_known_ones_and_a_toy_registers() -> None:
    from procedures import (
        ProcedureSpec,
        get_procedure,
        register_procedure,
        registered_procedures,
        unregister_procedure,
    )

    with pytest.raises(KeyError, match="known: sweep, three-omega, softening"):
        get_procedure("nothing")

    @dataclasses.dataclass(frozen=True)
    class ToyConfig:
        device: str = "x"

    toy = ProcedureSpec("toy", ToyConfig, lambda *a, **k: None)
    register_procedure(toy)
    try:
        assert get_procedure("toy") is toy and registered_procedures()[-1] is toy
        with pytest.raises(ValueError, match="already registered"):
            register_procedure(dataclasses.replace(toy, help="other"))
        with pytest.raises(ValueError, match="already registered"):
            register_procedure(dataclasses.replace(get_procedure("sweep"), help="other"))
    finally:
        unregister_procedure("toy")
    assert "toy" not in [s.name for s in registered_procedures()]


@pytest.fixture(scope="module")
def small_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A short sweep and ring-down on one simulated bench (built once)."""
    from procedures import RingdownConfig, SweepConfig, run_ringdown, run_sweep
    from sim_backend import simulated_station

    dev = "cantilever-1"

    def build(out: Path) -> None:
        bench = simulated_station([dev], seed=1)
        run_sweep(bench, SweepConfig(device=dev, points=31, q_guess=300), out / "sweep.h5")
        cfg = RingdownConfig(device=dev, repeats=1, points=21, q_guess=300)
        run_ringdown(bench, cfg, out / "ringdown.h5")

    out = once_per_session(tmp_path_factory, "registry-small-runs", build)[0]
    return {name: out / f"{name}.h5" for name in ("sweep", "ringdown")}


_REPORT_PROBE = """
import json, sys
from labgyro.cli import main
rc = main(["report", sys.argv[1], "--out", sys.argv[2]])
mods = sorted(m for m in sys.modules if m.startswith("procedures"))
print(json.dumps({"rc": rc, "modules": mods}))
"""


def test_a_report_imports_only_its_procedures_module(
    small_runs: dict[str, Path], tmp_path: Path
) -> None:
    for procedure, module in (("sweep", "procedures._sweep"), ("ringdown", "procedures._ringdown")):
        got = _probe(_REPORT_PROBE, str(small_runs[procedure]), str(tmp_path / procedure))
        assert got["rc"] == 0, procedure
        assert module in got["modules"], procedure
        assert not set(UNNEEDED) & set(got["modules"]), (procedure, got["modules"])
        assert (tmp_path / procedure).is_dir()
