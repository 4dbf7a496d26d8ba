"""``listNodes`` of the simulated HF2 data server, with the flags of ``zhinst.core.ziListEnum``.

Without ``recursive`` only the direct children of the path are listed (branches too); with
``leavesonly`` only leaves; ``absolute`` gives ``/devN/...`` paths, else paths relative to
the listed node. Paths are lower case (``zhinst.utils.disable_everything`` compares
``node.lower()`` with branch names; zhinst-toolkit's ``child_nodes`` maps ``/dev1234/...``
back onto its tree). The keyword form (``recursive=True, leavesonly=True``), which the
toolkit uses, lists absolute paths, as the server does for it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sim_backend.zi._nodes import NodeStore

__all__ = ["LIST_FLAGS", "list_nodes"]

#: ``zhinst.core.ziListEnum`` bits.
LIST_FLAGS: dict[str, int] = {
    "recursive": 1,
    "absolute": 2,
    "leavesonly": 4,
    "settingsonly": 8,
    "streamingonly": 16,
    "subscribedonly": 32,
    "basechannel": 64,
    "getonly": 128,
    "excludestreaming": 1 << 20,
    "excludevectors": 1 << 24,
}


def _flags_of(flags: int, kwargs: Mapping[str, Any]) -> int:
    if kwargs:  # keyword form: absolute paths, as the server gives the toolkit
        flags |= LIST_FLAGS["absolute"]
    for name, bit in LIST_FLAGS.items():
        key = "basechannelonly" if name == "basechannel" else name
        if kwargs.get(key) or kwargs.get(name):
            flags |= bit
    return flags


def _keep(store: NodeStore, leaf: str, flags: int) -> bool:
    spec = store.specs[leaf]
    if flags & LIST_FLAGS["settingsonly"] and not (spec.writable and not spec.is_sample):
        return False
    if flags & LIST_FLAGS["streamingonly"] and not spec.is_sample:
        return False
    if flags & LIST_FLAGS["excludestreaming"] and spec.is_sample:
        return False
    return not (flags & LIST_FLAGS["getonly"] and (spec.is_sample or not spec.readable))


def list_nodes(
    store: NodeStore, serial: str, rel: str, flags: int, kwargs: Mapping[str, Any]
) -> list[str]:
    """Nodes under device-relative ``rel`` (wildcards allowed) as ``listNodes`` returns them.

    Parameters
    ----------
    store : NodeStore
        The device's nodes.
    serial : str
        Device id (lower case), the prefix of absolute paths.
    rel : str
        Device-relative path; ``""`` or ``"*"`` is the device root.
    flags : int
        ``ziListEnum`` bits given positionally or as ``flags=``.
    kwargs : mapping
        The keyword flags (``recursive=True`` ...).

    Returns
    -------
    list of str
        Paths, absolute (``/devN/...``) or relative to ``rel``, lower case, sorted.
    """
    flags = _flags_of(flags, kwargs)
    base = rel.strip("/").rstrip("*").rstrip("/")
    wild = "*" in rel.strip("/").rstrip("*")
    leaves = [p for p in store.match(rel or "*") if _keep(store, p, flags)]
    recursive = bool(flags & LIST_FLAGS["recursive"]) or (rel.endswith("*") and not base)
    out: set[str] = set()
    for leaf in leaves:
        if flags & LIST_FLAGS["leavesonly"] or recursive or leaf == base or wild:
            if recursive and not (flags & LIST_FLAGS["leavesonly"]):
                parts = leaf.split("/")
                depth0 = len(base.split("/")) if base else 0
                for k in range(depth0 + 1, len(parts)):
                    out.add("/".join(parts[:k]))
            out.add(leaf)
        else:  # the direct child of base on the way to this leaf
            tail = leaf[len(base) + 1 :] if base else leaf
            out.add(f"{base}/{tail.split('/')[0]}" if base else tail.split("/")[0])
    if flags & LIST_FLAGS["absolute"]:
        return sorted(f"/{serial}/{p}" for p in out)
    cut = len(base) + 1 if base and not wild else 0
    return sorted(p[cut:] if p != base else p.split("/")[-1] for p in out)
