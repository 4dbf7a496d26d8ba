"""Options shared by several procedures, declared once: flag, units, help.

A config field that takes one of them is ``shared("--flag", default)`` (the default stays the
config's own); ``help=``/``units=`` and the :func:`~procedures.param` keywords override.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from procedures._registry import param

__all__ = ["SHARED_OPTIONS", "shared"]

#: flag -> the keywords of :func:`procedures.param` it is declared with
SHARED_OPTIONS: dict[str, dict[str, Any]] = {
    "--avg-tc": {"units": "", "help": "averaging per point, in filter time constants"},
    "--bandwidth-hz": {"units": "Hz", "help": "designed PLL bandwidth"},
    "--current-gain": {"units": "V/A", "help": "HF2TA current gain (a decade)", "metavar": "V/A"},
    "--device": {"units": "", "help": "catalog device id (see 'labgyro devices')"},
    "--drive-vpp": {"units": "V", "help": "AC drive at the die, peak-to-peak", "metavar": "V"},
    "--dual": {"units": "", "help": "track the sense mode too (split, split model)"},
    "--duration-s": {"units": "s", "help": "tracking time (lab s)"},
    "--input-range-v": {"units": "V", "help": "HF2 signal input range"},
    "--lock-timeout-s": {
        "units": "s",
        "help": "fail when a PLL has not locked in this time (default: from the loop design)",
    },
    "--max-refinements": {"units": "", "help": "re-centred fine sweeps at most"},
    "--mode": {"units": "", "help": "mode rung down", "choices": ("drive", "sense")},
    "--no-agc": {"units": "", "help": "do not hold the amplitude with a PID", "negate": True},
    "--no-suspend": {
        "units": "",
        "help": "do not suspend while a PLL is unlocked or an input clips",
        "negate": True,
    },
    "--points": {"units": "", "help": "points of the fine sweep"},
    "--poll-s": {"units": "s", "help": "poll period of the table and of the PLL records"},
    "--probe-fraction": {
        "units": "",
        "help": "the search runs at this fraction of the largest amplitude",
    },
    "--q-guess": {
        "units": "",
        "help": "expected Q (default: the catalog's initial Q; give it for aged dies)",
    },
    "--range-linewidths": {"units": "", "help": "PLL frequency range in linewidths"},
    "--relock-interval-s": {
        "units": "s",
        "help": "relock an unlocked PLL this often (default max(1 s, 20 / bandwidth))",
    },
    "--resume-after-s": {
        "units": "s",
        "help": "resume once a suspension's cause has held this long (default: the PLL settle)",
    },
    "--sense-vdc": {
        "units": "V",
        "help": "sidewall DC bias with --dual (default 75 % of its limit)",
        "metavar": "V",
    },
    "--settle-inaccuracy": {
        "units": "",
        "help": "residual transient allowed before a point is averaged",
    },
    "--settle-taus": {"units": "", "help": "PLL settle in slowest-loop time constants"},
    "--span-linewidths": {"units": "", "help": "fine sweep span in linewidths"},
    "--suspend-timeout-s": {"units": "s", "help": "fail after a suspension this long"},
    "--target-gap-fraction": {
        "units": "",
        "help": "motion amplitude before the decay, as a fraction of the gap",
    },
    "--vdc": {"units": "V", "help": "DC bias at the die (default 20 % of pull-in)", "metavar": "V"},
}


def shared(flag: str, default: Any = dataclasses.MISSING, **override: Any) -> Any:
    """A config field set by the shared option ``flag`` (:data:`SHARED_OPTIONS`)."""
    kw = {**SHARED_OPTIONS[flag], **override}
    units, help_ = kw.pop("units"), kw.pop("help")
    metadata = param(flag, units, help_, **kw)
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)
