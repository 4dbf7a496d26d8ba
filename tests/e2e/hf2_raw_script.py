"""A raw HF2 script, written as for a real HF2LI, run on the default simulated bench.

Everything below the connection is plain ``zhinst.core`` / ``zhinst.utils`` /
zhinst-toolkit usage; only the line marked CONNECTION differs from a script for a real HF2
(there: ``daq = zhinst.core.ziDAQServer("localhost", 8005, 1)``). The script waits on the wall
clock (``time.sleep``, ``time.time`` time-outs) like any client. It prints one JSON line.

Usage: ``python tests/e2e/hf2_raw_script.py [--speed K] [--out DIR]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import zhinst.utils
from zhinst.toolkit import Session

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from sim_backend import SimBench


def main() -> int:
    """Run the script; exit 0 when every check held."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--out", default=".")
    args = ap.parse_args()

    bench = SimBench()
    daq = bench.hf2_connection(speed=args.speed)  # CONNECTION
    dev = "dev1234"
    daq.connectDevice(dev, "USB")
    daq.setDebugLevel(3)
    zhinst.utils.disable_everything(daq, dev)

    # drive the bottom electrode: 5 V DC + 0.05 V peak AC at the die (Tabor gain 50)
    daq.set(
        [
            (f"/{dev}/sigouts/0/range", 1.0),
            (f"/{dev}/sigouts/0/offset", 5.0 / 50.0),
            (f"/{dev}/sigouts/0/amplitudes/*", 0.0),
            (f"/{dev}/sigouts/0/amplitudes/6", 0.05 / 50.0),
            (f"/{dev}/sigouts/0/enables/6", 1),
            (f"/{dev}/sigouts/0/on", 1),
            (f"/{dev}/demods/*/order", 4),
            (f"/{dev}/demods/0/timeconstant", 0.005),
            (f"/{dev}/demods/0/rate", 1800),
            (f"/{dev}/demods/0/enable", 1),
            (f"/{dev}/oscs/0/freq", 40e3),
        ]
    )
    daq.sync()

    # poll: 0.5 s of wall time buffered since subscribe, returned by one poll
    path = f"/{dev}/demods/0/sample"
    daq.subscribe(path)
    time.sleep(0.5)
    data = daq.poll(0.1, 500, 0, True)
    daq.unsubscribe("*")
    ts = data[path]["timestamp"]
    poll_s = (float(ts[-1]) - float(ts[0])) / daq.getInt(f"/{dev}/clockbase")

    # the toolkit's sweeper on the same connection, auto bandwidth, saved as HDF5
    session = Session("localhost", connection=daq)
    device = session.connect_device(dev)
    sweeper = session.modules.sweeper
    sweeper.device(device)
    sweeper.gridnode(device.oscs[0].freq)
    sweeper.start(39.9e3)
    sweeper.stop(40.3e3)
    sweeper.samplecount(81)
    sweeper.bandwidthcontrol(2)
    sweeper.settling.inaccuracy(1e-3)
    sweeper.averaging.tc(5)
    sweeper.averaging.sample(5)
    sweeper.save.directory(args.out)
    sweeper.save.filename("raw_sweep")
    sweeper.save.fileformat("hdf5")
    sweeper.subscribe(device.demods[0].sample)
    t0 = time.time()
    lab0_s = daq.getDouble(f"/{dev}/status/time")
    sweeper.execute()
    sweeper.wait_done(timeout=120.0, sleep_time=0.2)
    wall_s = time.time() - t0
    sweeper.save.save(1)
    result = sweeper.read()
    rec = result[device.demods[0].sample][0][0]
    r = np.hypot(rec["x"], rec["y"])
    f_peak = float(rec["grid"][int(np.argmax(r))])
    overload = int(daq.getInt(f"/{dev}/status/flags/adcclip/0"))
    truth = bench.truth("cantilever-1")  # the simulator's own resonance, for the check
    daq.set(f"/{dev}/sigouts/*/on", 0)
    out = {
        "poll_s": poll_s,
        "sweep_points": int(rec["grid"].size),
        "sweep_wall_s": wall_s,
        # how long the sweep takes on the instrument: its last point's time since execute
        "sweep_lab_s": float(rec["timestamp"][-1]) / 210e6 - lab0_s,
        "f_peak_hz": f_peak,
        "f_true_hz": truth.f_drive_damped_hz,
        "overload": overload,
        "saved": [str(p) for p in Path(args.out).glob("raw_sweep_*/raw_sweep.h5")],
    }
    print(json.dumps(out))
    ok = (
        abs(poll_s - 0.6) < 0.06
        and out["sweep_points"] == 81
        and abs(f_peak - truth.f_drive_damped_hz) < 25.0  # within a linewidth (feedthrough)
        and overload == 0
        and out["saved"]
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
