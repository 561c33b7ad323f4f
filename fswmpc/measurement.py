"""The measurement a controller receives each control period.

Produced by the simulated cell and by the live drivers alike, after the
revolution average (:func:`fswmpc.signals.revolution_average`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Measurement:
    """What the controller sees at one control instant (revolution averages)."""

    t_s: float
    T_probe_degC: float
    T_shoulder_degC: float
    F_N: float
    rpm_applied: float
    z_applied_mm: float
    tc_ok: bool = True
    force_ok: bool = True
