"""Station: interlock before anything is written, limits, and a safe state that never raises."""

from __future__ import annotations

from typing import Any

import pytest

from labgyro import InterlockError, StationConfigError
from labgyro.station import InstrumentsConfig, Station, parse_station_config
from sim_backend import simulated_station


def _writes(station: Station) -> list[Any]:
    conn = station.bench.hf2_connection()
    return [c for c in conn.calls if c[0] in ("set", "syncSet")]


def test_die_voltage_limit_is_the_smallest_cap() -> None:
    st = simulated_station(["cantilever-1", "crab-leg-2"], seed=0)
    assert st.die_voltage_limit_v("cantilever-1") == pytest.approx(45.0 * 0.8)
    assert st.die_voltage_limit_v("crab-leg-2") == pytest.approx(15.0 * 0.8)
    assert st.drive_gain_v_per_v("cantilever-1") == 50.0


def test_interlock_refuses_before_any_write() -> None:
    st = simulated_station(["crab-leg-2"], seed=0)
    st.bench.hf2_connection().calls.clear()
    with pytest.raises(InterlockError, match="exceeds its limit 12 V"):
        st.set_drive("crab-leg-2", vdc_v=11.0, vac_pk_v=1.5)
    with pytest.raises(InterlockError):
        st.set_drive("crab-leg-2", vdc_v=float("nan"), vac_pk_v=0.1)
    with pytest.raises(InterlockError):
        st.set_drive("crab-leg-2", vdc_v=0.0, vac_pk_v=-0.1)
    assert _writes(st) == []


def test_set_drive_converts_die_volts_through_the_tabor() -> None:
    st = simulated_station(["cantilever-1"], seed=0)
    out = st.set_drive("cantilever-1", vdc_v=2.5, vac_pk_v=0.05)
    assert out.offset_v == pytest.approx(0.05)  # 2.5 V / gain 50
    assert out.amplitude_vpk == pytest.approx(0.001)
    truth = st.bench.truth("cantilever-1")
    assert truth is not None
    assert truth["vdc_at_die_v"] == pytest.approx(2.5)
    assert truth["vac_at_die_pk_v"] == pytest.approx(0.05)


def test_station_cap_tightens_the_limit() -> None:
    st = simulated_station(["cantilever-1"], seed=0)
    data = st.bench.station_config()
    data["limits"] = {"die_voltage_margin": 0.5, "max_die_voltage_v": 10.0}
    cfg = parse_station_config(data)
    capped = Station(cfg, clock=st.clock, instruments=st.instruments)
    assert capped.die_voltage_limit_v("cantilever-1") == pytest.approx(10.0)
    with pytest.raises(InterlockError):
        capped.check_drive("cantilever-1", vdc_v=9.0, vac_pk_v=1.5)


def test_unknown_devices_are_clear_errors() -> None:
    st = simulated_station(["cantilever-1"], seed=0)
    with pytest.raises(StationConfigError, match="not on this station"):
        st.wiring("crab-leg-2")
    data = st.bench.station_config()
    data["wiring"][0]["device"] = "cantilever-77"
    cfg = parse_station_config(data, source="bench.yaml")
    with pytest.raises(StationConfigError, match=r"bench.yaml: wiring\[0\].device: unknown device"):
        Station.from_session(cfg, session=None, clock=st.clock, source="bench.yaml")  # type: ignore[arg-type]


def test_safe_state_turns_outputs_off_and_never_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    st = simulated_station(["cantilever-1"], seed=0)
    st.set_drive("cantilever-1", vdc_v=2.0, vac_pk_v=0.1)
    nodes = st.bench.hf2.nodes.values
    assert nodes["sigouts/0/on"] == 1
    assert st.safe_state() == {"hf2li": None, "tabor": None}
    assert nodes["sigouts/0/on"] == 0
    assert nodes["sigouts/0/offset"] == 0.0
    assert nodes["sigouts/0/amplitudes/6"] == 0.0

    def broken() -> None:
        raise RuntimeError("USB cable pulled")

    monkeypatch.setattr(st.hf2, "safe_state", broken)
    report = st.safe_state()
    assert "USB cable pulled" in str(report["hf2li"])
    assert report["tabor"] is not None


# ------------------------------------------------------------------ the instrument registry
class _ToyDriver:
    """A toy instrument driver: what a new vendor package would provide."""

    def __init__(self, address: str, fail: bool) -> None:
        self.name = "toy"
        self.address = address
        self.fail = fail
        self.calls: list[str] = []

    def snapshot(self) -> dict[str, Any]:
        return {"address": self.address}

    def safe_state(self) -> None:
        self.calls.append("safe_state")
        if self.fail:
            raise RuntimeError("toy stuck")

    def close(self) -> None:
        self.calls.append("close")


def test_an_instrument_is_one_registration_and_its_section() -> None:
    from pydantic import BaseModel, ConfigDict

    from labgyro.station import DriverInstrument, register_instrument, unregister_instrument

    class ToyConfig(BaseModel):  # its station-file section model
        model_config = ConfigDict(extra="forbid", frozen=True)
        address: str
        fail: bool = False

    class ToyInstruments(InstrumentsConfig):
        toy: ToyConfig | None = None

    register_instrument("toy", "toy", lambda sec, ctx: DriverInstrument(_ToyDriver(**dict(sec))))
    try:
        sim = simulated_station(["cantilever-1"], seed=0)
        for fail in (False, True):
            inst = ToyInstruments(
                **dict(sim.config.instruments), toy=ToyConfig(address="x", fail=fail)
            )
            cfg = sim.config.model_copy(update={"instruments": inst})
            given = {k: v for k, v in sim.instruments.items() if k != "tabor"}
            with Station.connect(cfg, clock=sim.clock, given=given) as st:
                assert list(st.instruments) == ["hf2li", "hf2ta", "tabor", "toy"]
                toy = st.instruments["toy"].driver
                assert st.snapshot()["toy"] == {"address": "x"}
                report = st.safe_state()
                assert report["hf2li"] is None and report["tabor"] is None  # the others too
                assert report["toy"] == (None if not fail else "RuntimeError: toy stuck")
            assert toy.calls == ["safe_state", "close"]  # closed on leaving the block
        sim.close()
    finally:
        unregister_instrument("toy")
