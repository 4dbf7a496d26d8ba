"""labgyro sim serve: the simulated socket instruments answer the real drivers on loopback."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from labgyro import WallClock
from labgyro.station import load_station_config


def test_served_instruments_answer_the_drivers(tmp_path: Path) -> None:
    from drivers.aerotech import Soloist
    from drivers.ika import HotPlate

    station = tmp_path / "served.yaml"
    proc = subprocess.Popen(
        [sys.executable, "-m", "labgyro.cli", "sim", "serve", "--duration-s", "20",
         "--station-out", str(station)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        t0 = time.monotonic()
        while not station.exists() and time.monotonic() - t0 < 15:
            time.sleep(0.1)
        time.sleep(0.2)
        cfg = load_station_config(station)  # the printed file is a valid station file
        sol = cfg.instruments.soloist
        hp = cfg.instruments.hotplate
        assert sol is not None and hp is not None
        clock = WallClock()
        with Soloist(
            (sol.host, sol.port), clock=clock, max_rate_dps=sol.max_rate_dps,
            max_accel_dps2=sol.max_accel_dps2,
        ) as table:  # fmt: skip
            table.connect()
            assert abs(table.velocity_dps()) < 1.0
            assert "ENABLED" not in str(table.axis_status())
        with HotPlate(hp.url, max_temp_c=hp.max_temp_c, clock=clock) as plate:
            plate.open()
            assert 15.0 < plate.plate_temp_c() < 30.0
            assert plate.identify()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
