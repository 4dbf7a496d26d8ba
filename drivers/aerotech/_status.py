"""AXISSTATUS and AXISFAULT words of the Soloist, decoded into named flags.

Bit positions are those of the older Soloist firmware (reference/instruments.md, from
Aerotech's EPICS driver and BLISS); newer firmware moves some of them (open point). Bits
that carry no name here are kept in the value and reported as ``bit N``.
"""

from __future__ import annotations

import enum

__all__ = ["AxisFault", "AxisStatus", "flag_names"]


class AxisStatus(enum.IntFlag):
    """Bits of the ``AXISSTATUS()`` word (older Soloist firmware)."""

    ENABLED = 1 << 0
    HOMED = 1 << 1
    IN_POSITION = 1 << 2
    MOVE_ACTIVE = 1 << 3
    HOMING = 1 << 14
    CW_LIMIT = 1 << 22
    CCW_LIMIT = 1 << 23
    ESTOP = 1 << 31


class AxisFault(enum.IntFlag):
    """Bits of the ``AXISFAULT()`` word (older Soloist firmware)."""

    POSITION_ERROR = 1 << 0
    OVER_CURRENT = 1 << 1
    CW_HARD_LIMIT = 1 << 2
    CCW_HARD_LIMIT = 1 << 3
    CW_SOFT_LIMIT = 1 << 4
    CCW_SOFT_LIMIT = 1 << 5
    AMPLIFIER = 1 << 6
    ESTOP = 1 << 11


def flag_names(flags: enum.IntFlag) -> list[str]:
    """Names of the bits set in ``flags``, lowest bit first; unnamed bits as ``bit N``.

    Parameters
    ----------
    flags : AxisStatus or AxisFault
        A decoded status or fault word.

    Returns
    -------
    list of str
        E.g. ``["POSITION_ERROR", "bit 9"]``; empty when no bit is set.
    """
    value = int(flags)
    known = {int(m): str(m.name) for m in type(flags) if m.name is not None}
    out: list[str] = []
    bit = 0
    while value >> bit:
        mask = 1 << bit
        if value & mask:
            out.append(known.get(mask, f"bit {bit}"))
        bit += 1
    return out
