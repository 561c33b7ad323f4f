"""The process and cell sections of a recipe: ``[model]``, ``[operating_point]``, ``[limits]``,
``[cell]``, ``[weld]``, and the cross-check helpers every section uses."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from fswmpc import process
from fswmpc.schema import ConfigError, spec

if TYPE_CHECKING:  # python-control and numpy only where the model is exported
    import control
    import numpy as np

DEFAULT_RECIPE_NAME = "paper.toml"


#: Bounds of the absolute commands: no FSW spindle turns faster, no robot reaches farther [rpm, mm].
MAX_RPM = 30000.0
MAX_Z_MM = 1000.0
#: Longest weld (traverse) a recipe or a step-test program may describe [s]. Simulating it
#: allocates about 10 plant-rate arrays over the whole duration (3600 s at 1000 Hz: ~300 MB).
MAX_DURATION_S = 3600.0
#: Longest MPC prediction horizon in control periods: building the QP grows steeply with it
#: (200 periods with one move per period: ~15 s; 1000 periods: minutes).
MAX_HORIZON_PERIODS = 200


@dataclass(frozen=True)
class ModelParams:
    """Process model of equations (7)-(8), Table 1 of the paper.

    T = Kp_T/(tau_T s+1) e^{-Td_T s} [w* + Kp_W F]
    F = K_F wn^2 (tau_z s+1)^2/(s^2+2 zeta wn s+wn^2) e^{-Td_F s} [z* + Kp_Z T]
    """

    Kp_T: float = spec(
        unit="degC/rpm",
        doc="temperature gain; 0.001-1 degC/rpm (Table 1: 0.04): below, 1000 rpm move the weld less than"
        " 1 degC (speed does not control temperature); above, 100 rpm would move it 100 degC",
        ge=0.001,
        le=1.0,
    )
    tau_T: float = spec(
        unit="s",
        doc="temperature time constant; at most 100 s (a thermocouple in the tool answers within seconds)",
        gt=0,
        le=100.0,
    )
    Td_T: float = spec(unit="s", doc="temperature delay, whole cell (command to measurement)", gt=0, le=5)
    Kp_W: float = spec(
        unit="rpm/N",
        doc="coupling: force acts on temperature like this many rpm per N; within +-10 rpm/N (Table 1: 0.5;"
        " at 10 a 100 N change would act like 1000 rpm)",
        ge=-10.0,
        le=10.0,
    )
    Kp_Z: float = spec(
        unit="mm/degC",
        doc="coupling: temperature acts on force like this many mm per degC; within +-0.1 mm/degC (Table 1:"
        " 0; at 0.1 a 10 degC change would act like a whole mm of plunge)",
        ge=-0.1,
        le=0.1,
    )
    K_F: float = spec(
        unit="N/mm",
        doc="force DC gain (Kp_F / wn^2), half the lumped stiffness k; 10 N/mm (a soft fixture) to 1e6 N/mm"
        " (1 um per kN, stiffer than a CNC mill's 0.05 mm/kN)",
        ge=10.0,
        le=1.0e6,
    )
    tau_z: float = spec(
        unit="s", doc="double-zero time constant of the force model; at most 10 s (Table 1: 0.07)", ge=0, le=10.0
    )
    zeta: float = spec(
        doc="damping ratio of the robot-workpiece resonance; at least 0.01 (a loaded arm in contact with a plate"
        " is damped)",
        ge=0.01,
        lt=10,
    )
    fn_hz: float = spec(
        unit="Hz",
        doc="natural frequency of the resonance; 0.05-50 Hz (Table 1: 0.7; a stiff mill's a few Hz)",
        ge=0.05,
        le=50.0,
    )
    Td_F: float = spec(unit="s", doc="force delay, whole cell (command to measurement)", gt=0, le=5)

    @property
    def wn(self) -> float:
        """Natural frequency in rad/s."""
        return 2.0 * math.pi * self.fn_hz

    @property
    def Kp_F(self) -> float:
        """Numerator gain of equation (8) in N/mm*(rad/s)^2 (the paper's Kp_F)."""
        return self.K_F * self.wn**2

    def replace(self, **changes: float) -> ModelParams:
        return dataclasses.replace(self, **changes)

    def to_statespace(self) -> control.StateSpace:
        """The model without its delays as a python-control state space (inputs ``rpm_cmd``,
        ``z_cmd_mm``; outputs ``T_degC``, ``F_N``; deviations): :func:`fswmpc.process.to_statespace`."""
        return process.to_statespace(self)

    def to_tf(self) -> control.TransferFunction:
        """The model without its delays as a 2x2 python-control transfer function."""
        return process.to_tf(self)

    def frequency_response(self, omega: np.ndarray | None = None) -> control.FrequencyResponseData:
        """The model's exact-delay frequency response (exp(-j w Td), no Pade) at ``omega`` rad/s."""
        return process.to_frd(self, omega)


@dataclass(frozen=True)
class OperatingPoint:
    """Absolute values around which the model's deviations are taken."""

    rpm: float = spec(unit="rpm", doc="spindle speed", gt=0)
    z_mm: float = spec(unit="mm", doc="commanded vertical tool position z* (larger = deeper)")
    T_degC: float = spec(
        unit="degC",
        doc="probe interface temperature; below [supervisor] T_degrade_degC and T_max_degC",
        ge=-273.15,
    )
    F_N: float = spec(unit="N", doc="axial force; strictly between [supervisor] F_min_N and F_max_N", gt=0)


@dataclass(frozen=True)
class Limits:
    """Hardware protection limits of the commands (absolute values).

    Rates: the paper gives no numbers. 1000 rpm/s is a modest slew for a servo
    spindle (fig21's 10 degC sinusoid at 0.2 Hz needs about 320 rpm/s at unit
    magnitude); 2 mm/s is a gentle vertical correction for a loaded robot arm
    (a 500 N force step is 1 mm of z*).
    """

    rpm_min: float = spec(
        unit="rpm",
        doc="lowest spindle speed command (the exit's ramp-down target, sent in the robot's SPN frame with 1 decimal)",
        gt=0,
        le=MAX_RPM,
        step=0.1,
    )
    rpm_max: float = spec(unit="rpm", doc="highest spindle speed command", gt=0, le=MAX_RPM)
    z_min_mm: float = spec(unit="mm", doc="shallowest z* command", ge=-MAX_Z_MM, le=MAX_Z_MM)
    z_max_mm: float = spec(unit="mm", doc="deepest z* command", ge=-MAX_Z_MM, le=MAX_Z_MM)
    rpm_rate: float = spec(
        1000.0,
        unit="rpm/s",
        doc="largest spindle speed slew (the exit's ramp-down rate, sent in the SPN frame with 1 decimal)",
        gt=0,
        le=20000.0,
        step=0.1,
    )
    z_rate: float = spec(2.0, unit="mm/s", doc="largest z* slew (a robot arm under load: a few mm/s)", gt=0, le=50.0)


@dataclass(frozen=True)
class CellParams:
    """The cell around the process: rates, sensors, latencies (the material's softening: [material]).

    Table 1's delays are the whole cell's. The simulated cell splits them into
    the serial link latency, the robot's wait for its next update tick (half a
    robot period on average), the revolution-average filter (half a revolution
    at the operating speed) and the remaining process transport delay, so that
    command-to-measurement delay equals Td_T / Td_F exactly (see
    :func:`fswmpc.recipe.delays.delay_budget`).
    """

    control_rate_hz: float = spec(20.0, unit="Hz", doc="controller rate (commands sent)", gt=0, le=1000)
    robot_rate_hz: float = spec(10.0, unit="Hz", doc="robot applies commands at this rate", gt=0, le=1000)
    plant_rate_hz: float = spec(
        1000.0,
        unit="Hz",
        doc="plant integration rate in simulation (memory and time of a simulation grow with it)",
        ge=500,
        le=2000,
    )
    tc_rate_hz: float = spec(333.0, unit="Hz", doc="thermocouple sample rate", gt=0, le=2000)
    force_rate_hz: float = spec(2500.0, unit="Hz", doc="dynamometer sample rate", gt=0, le=10000)
    link_latency_s: float = spec(0.01, unit="s", doc="serial link latency laptop -> robot", ge=0, le=1.0)
    T_ripple_probe_degC: float = spec(
        6.0, unit="degC", doc="probe ripple amplitude at spindle frequency; at most 100 degC", ge=0, le=100.0
    )
    T_ripple_shoulder_degC: float = spec(
        3.0, unit="degC", doc="shoulder ripple amplitude; at most 100 degC", ge=0, le=100.0
    )
    F_ripple_N: float = spec(
        750.0, unit="N", doc="axial force ripple amplitude at spindle frequency; at most 20000 N", ge=0, le=20000.0
    )
    T_noise_degC: float = spec(0.5, unit="degC", doc="thermocouple noise (std); at most 50 degC", ge=0, le=50.0)
    F_noise_N: float = spec(40.0, unit="N", doc="dynamometer noise (std); at most 5000 N", ge=0, le=5000.0)
    shoulder_offset_degC: float = spec(
        -25.0, unit="degC", doc="shoulder minus probe temperature; within +-500 degC", ge=-500.0, le=500.0
    )
    seed: int = spec(1, doc="random seed for sensor noise (an integer >= 0)", ge=0)


@dataclass(frozen=True)
class WeldParams:
    """The recipe's own weld, run by ``--scenario recipe`` (and by the live runtime).

    Set-points are schedules of ``[t_s, value]`` steps in absolute units.
    """

    duration_s: float = spec(40.0, unit="s", doc="traverse duration", gt=0, le=MAX_DURATION_S)
    settle_s: float = spec(5.0, unit="s", doc="metrics start after this (shorter than duration_s)", ge=0)
    loops: str = spec("both", doc="closed loops", choices=("none", "temperature", "force", "both"))
    travel_mm_min: float = spec(300.0, unit="mm/min", doc="travel speed", gt=0)
    T_window_degC: float = spec(
        10.0,
        unit="degC",
        doc="quality window: the weld is good while |T - T*| stays within this (the paper's +-10 degC)",
        gt=0,
    )
    F_window_N: float = spec(250.0, unit="N", doc="quality window of the axial force: |F - F*| within this", gt=0)
    window_grace_s: float = spec(
        5.0,
        unit="s",
        doc="after a set-point step (a change of at least half a window in one period) the windows"
        " wait this long: a step's own transient is not a quality failure",
        ge=0,
    )
    controller: str = spec(
        "",
        doc="controller to weld with when --controller is not given (written by fswmpc select);"
        " empty: the paper's integral controller",
    )
    T_ref_degC: list[list[float]] = spec(
        [[0.0, 550.0]],
        unit="degC",
        doc="probe temperature set-point steps; every value below [supervisor] T_degrade_degC",
    )
    F_ref_N: list[list[float]] = spec(
        [[0.0, 4000.0]],
        unit="N",
        doc="axial force set-point steps; every value strictly between [supervisor] F_min_N and F_max_N",
    )


def check_model(m: ModelParams, source: str, section: str, control_rate_hz: float | None = None) -> None:
    """Cross-checks of a ``[model]`` (or ``[plant]``) whose fields are each in range.

    The coupling loop (heat -> temperature -> force through Kp_Z -> heat through Kp_W) has the
    static gain Kp_T Kp_W K_F Kp_Z: at 1 the process has no steady state (more heat, more force,
    more heat), beyond it none that holds; and the resonance of a controllers' model must lie
    below the Nyquist frequency of the control rate, where its sampled model still sees it.
    """
    g = m.Kp_T * m.Kp_W * m.K_F * m.Kp_Z
    if abs(g) >= 1.0:
        raise ConfigError(
            source,
            f"[{section}] Kp_Z",
            f"the coupling loop's static gain Kp_T Kp_W K_F Kp_Z is {g:.3g}: temperature and force drive each"
            f" other without a steady state; allowed: |Kp_T Kp_W K_F Kp_Z| < 1, here |Kp_Z| <"
            f" {abs(m.Kp_Z / g):.3g} mm/degC",
        )
    if control_rate_hz is not None:
        nyquist = control_rate_hz / 2.0
        _require(
            m.fn_hz < nyquist,
            source,
            f"[{section}] fn_hz",
            f"{m.fn_hz:g} Hz is not below the control rate's Nyquist frequency ({nyquist:g} Hz at [cell]"
            f" control_rate_hz = {control_rate_hz:g}): sampled at the control rate the resonance aliases;"
            f" allowed: fn_hz < {nyquist:g} Hz (or raise control_rate_hz)",
        )


def _require(ok: bool, source: str, where: str, problem: str) -> None:
    if not ok:
        raise ConfigError(source, where, problem)


def _check_schedule(points: list[list[float]], source: str, where: str) -> None:
    if not points:
        raise ConfigError(source, where, "empty schedule; give at least one [t_s, value] pair")
    last = -math.inf
    for i, p in enumerate(points):
        if len(p) != 2:
            raise ConfigError(source, f"{where}[{i}]", f"expected [t_s, value], got {p!r}")
        if p[0] < last:
            raise ConfigError(source, f"{where}[{i}]", "times must not decrease")
        last = p[0]
