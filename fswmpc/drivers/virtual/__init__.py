"""The virtual weld cell (``fswmpc cell``): emulated devices speaking the real protocols.

Names are imported lazily, so that the fault grammar (used by ``--help``) does
not pull in the simulator.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "VirtualCell": "fswmpc.drivers.virtual.cell",
    "VirtualOptions": "fswmpc.drivers.virtual.cell",
    "FAULT_KINDS": "fswmpc.drivers.virtual.faults",
    "Fault": "fswmpc.drivers.virtual.faults",
    "parse_fault": "fswmpc.drivers.virtual.faults",
    "parse_faults": "fswmpc.drivers.virtual.faults",
}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
