"""The virtual weld cell (``fswmpc cell``): emulated devices speaking the real protocols."""

from fswmpc.drivers.virtual.cell import VirtualCell, VirtualOptions
from fswmpc.drivers.virtual.faults import FAULT_KINDS, Fault, parse_fault, parse_faults

__all__ = ["FAULT_KINDS", "Fault", "VirtualCell", "VirtualOptions", "parse_fault", "parse_faults"]
