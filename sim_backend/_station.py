"""The simulated station: a :class:`~labgyro.station.Station` on a fresh :class:`SimBench`.

The real drivers run on top of the simulated instruments (zhinst-toolkit over the simulated
data server connection, the Soloist over loopback TCP, the hot plate over ``socket://``, the
N9010A over loopback VISA), so procedures cannot tell the difference and never ask. What
the simulator knows is recorded beside the measurement by a :class:`TruthRecorder` the
station hands every run (:attr:`Station.run_subscribers`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from labgyro.catalog import device
from labgyro.station import Station, StationConfig, parse_station_config
from sim_backend._bench import SimBench
from sim_backend._gyro_params import GyroParams
from sim_backend._truth import TruthRecorder
from sim_backend.zi import HF2Noise

__all__ = ["SimulatedStation", "simulated_station"]

_SOURCE = "<simulated bench>"


class SimulatedStation(Station):
    """A station whose instruments are a :class:`SimBench`'s.

    Attributes
    ----------
    bench : SimBench
        The simulated bench behind the instruments (tests and the CLI reach the physics,
        the fault injection and the servers through it).
    truth : TruthRecorder
        The recorder in :attr:`run_subscribers`.
    """

    def __init__(self, config: StationConfig, bench: SimBench, station: Station) -> None:
        super().__init__(
            config, clock=station.clock, instruments=station.instruments, source=station.source
        )
        self.bench = bench
        self.truth = TruthRecorder(bench)
        self.run_subscribers.append(self.truth)

    def snapshot(self) -> dict[str, Any]:
        """The station's snapshot, marked simulated, with the bench's seed."""
        snap = super().snapshot()
        snap["simulated"] = True
        snap["simulation"] = {"seed": self.bench.seed}
        return snap

    def close(self) -> None:
        """Close the instruments' links, then stop the bench's servers."""
        try:
            super().close()
        finally:
            self.bench.close()


def simulated_station(
    devices: Sequence[str],
    *,
    seed: int | None = 0,
    realtime: bool = False,
    q_state: str = "initial",
    table: bool = False,
    hotplate: bool = False,
    hotplate_options: dict[str, Any] | None = None,
    spectrum: bool = False,
    readout_noise: bool = True,
    hf2_options: Sequence[str] = ("PLL", "PID"),
    die_params: Mapping[str, GyroParams] | None = None,
) -> SimulatedStation:
    """A station on a fresh simulated bench with ``devices`` wired to outputs/inputs 0, 1.

    ``hf2_options`` are the simulated HF2LI's installed options (add ``"MF"`` for the
    multi-frequency routing a circular drive needs). ``die_params`` replaces catalog dies by
    given ones (a virtual wafer's drawn die, see :class:`SimBench`).

    ``readout_noise=False`` removes the detection chain's and the thermomechanical noise
    (the dies keep their own frequency noise): what the dies' noise model alone gives.

    The real zhinst-toolkit runs on top of the simulated data server connection. With
    ``table`` the dies sit on the simulated rate table, reached by :attr:`Station.table`
    (the Soloist driver over loopback TCP). With ``hotplate`` the dies sit on the simulated
    hot plate, reached by :attr:`Station.plate` (the NAMUR driver over ``socket://``), whose
    die temperature drives their f(T) and Q(T); ``hotplate_options`` are passed to
    :class:`sim_backend.ika.HotPlateThermal` (heating rate, lags, safety dial ...). With
    ``spectrum`` the first die's HF2 input is also seen by the simulated N9010A, reached by
    :attr:`Station.spectrum` (the pyvisa driver over loopback TCP).
    """
    for d in devices:
        device(d)  # clear error naming the known devices, before building anything
    from zhinst.toolkit import Session

    quiet: dict[str, Any] = {}
    if not readout_noise:
        quiet = {
            "noise": HF2Noise(
                hf2_input_noise_v_per_rthz=0.0, ta_voltage_noise_v_per_rthz=0.0, temp_k=1e-12
            ),
            "thermomechanical": False,
        }
    bench = SimBench(
        devices,
        seed=seed,
        realtime=realtime,
        q_state=q_state,
        table=table,
        hotplate=hotplate,
        hotplate_options=hotplate_options,
        spectrum=spectrum,
        hf2_options=hf2_options,
        die_params=die_params,
        **quiet,
    )
    try:
        cfg = parse_station_config(bench.station_config(), source=_SOURCE)
        # the simulated connection is duck-typed to zhinst.core.ziDAQServer
        conn: Any = bench.hf2_connection()
        session = Session("localhost", connection=conn)
        station = Station.from_session(cfg, session, clock=bench.clock, source=_SOURCE)
    except BaseException:
        bench.close()
        raise
    return SimulatedStation(cfg, bench, station)
