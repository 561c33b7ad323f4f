"""The virtual weld cell: emulated devices on real OS interfaces, paced by the wall clock.

Behind the devices is the simulator's plant (:class:`fswmpc.models.cell.SimulatedCell`),
advanced to the wall clock every few milliseconds. The robot, the
thermocouple receiver and the force ADC sit on pseudo-terminals and speak the
documented serial protocols; the spindle drive is a pymodbus server on
127.0.0.1 (TCP, and optionally RTU on a pseudo-terminal). The drivers cannot
tell it from the real cell, which is the point: the same driver code runs
against both.

Timeline (virtual-cell time, seconds since start): ``PLUNGE`` for
``approach_s`` with the tool out of contact (force ~0, thermocouples at
ambient: the moment to tare the dynamometer), then ``TRAVERSE`` for the
scenario's duration (the simulated weld, time 0 of the scenario at
``approach_s``), then ``RETRACT`` out of contact until stopped. The plunge
and dwell transients themselves are not emulated (the simulator starts on the
traverse at its operating point).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from fswmpc.drivers.config import CellConfig, load_cell_config
from fswmpc.drivers.virtual.faults import Fault, FaultSet
from fswmpc.drivers.virtual.pty import PtyPort
from fswmpc.models.cell import WARMUP_S, SimulatedCell
from fswmpc.recipe import Recipe
from fswmpc.scenarios import Scenario


@dataclass(frozen=True)
class VirtualOptions:
    """Emulation parameters of the virtual cell (not part of any controller's model)."""

    approach_s: float = 1.0  # PLUNGE phase, tool out of contact
    traverse_s: float | None = None  # None: the scenario's duration
    ambient_degC: float = 25.0  # thermocouples out of contact
    # Spindle torque EMULATION (the simulator has no torque model; no controller uses it):
    # sliding friction on a flat shoulder, M = M_idle + 2/3 mu F R.
    friction_coeff: float = 0.5
    shoulder_radius_mm: float = 7.5  # 15 mm shoulder
    idle_torque_Nm: float = 0.2
    # Dynamometer EMULATION: the simulator has the axial force only; the traverse and
    # side forces are taken as fixed fractions of it.
    force_ratio_xy: tuple[float, float] = (0.15, 0.03)
    amplifier_offset_V: tuple[float, float, float] = (0.01, -0.02, 0.05)  # what a tare removes
    robot_heartbeat_s: float = 0.2
    robot_watchdog_s: float = 1.0  # robot flags the host link lost after this silence
    step_s: float = 0.004  # pacing step of the plant and the sensor streams

    def __post_init__(self) -> None:
        if self.approach_s < 0 or (self.traverse_s is not None and self.traverse_s <= 0):
            raise ValueError("approach_s must be >= 0 and traverse_s > 0")
        if not 0.0005 <= self.step_s <= 0.02:
            raise ValueError("step_s must lie in 0.5..20 ms")


class VirtualCell:
    """Robot, spindle drive, thermocouple receiver and force ADC of one simulated weld.

    Use as a context manager (or ``start()`` / ``stop()``); ``endpoints`` and
    :meth:`config` tell drivers where to connect; :meth:`inject` scripts faults.
    """

    def __init__(
        self,
        recipe: Recipe,
        scenario: Scenario,
        config: CellConfig | None = None,
        *,
        seed: int | None = None,
        faults: list[Fault] | tuple[Fault, ...] = (),
        options: VirtualOptions = VirtualOptions(),
        spindle_port: int = 0,
        spindle_rtu: bool = False,
    ):
        self.recipe = recipe
        self.scenario = scenario
        self.config = load_cell_config() if config is None else config
        self.options = options
        self.traverse_s = scenario.duration_s if options.traverse_s is None else options.traverse_s
        self.faults = FaultSet()
        for f in faults:
            self.faults.add(f)
        self.sim = SimulatedCell(recipe, scenario, seed=seed, horizon_s=self.traverse_s)
        self.lock = threading.RLock()  # guards self.sim
        self.rng = np.random.default_rng(recipe.cell.seed + 7 if seed is None else seed + 7)
        self._spindle_port_req = spindle_port
        self._spindle_rtu = spindle_rtu
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._errors: list[BaseException] = []
        self.t0 = math.nan
        self.started = False

    # ------------------------------------------------------------------ life cycle
    def start(self) -> VirtualCell:
        from fswmpc.drivers.virtual.robot import VirtualRobot
        from fswmpc.drivers.virtual.spindle import VirtualSpindleDrive
        from fswmpc.drivers.virtual.streams import VirtualStreams

        if self.started:
            raise RuntimeError("virtual cell already started")
        self.robot_port = PtyPort()
        self.tc_port = PtyPort()
        self.force_port = PtyPort()
        self.robot = VirtualRobot(self, self.robot_port)
        self.streams = VirtualStreams(self, self.tc_port, self.force_port)
        self.spindle = VirtualSpindleDrive(self, self._spindle_port_req, rtu=self._spindle_rtu)
        self.t0 = time.monotonic()
        self.started = True
        try:
            self.spindle.start()
            self.streams.step(
                self.now_s()
            )  # the drive's registers hold plant values from the start
            for name, target in (
                ("vcell-streams", self.streams.run),
                ("vcell-robot", self.robot.run),
            ):
                th = threading.Thread(target=self._guard(target), name=name, daemon=True)
                th.start()
                self._threads.append(th)
        except BaseException:
            self.stop()
            raise
        return self

    def _guard(self, fn):
        def run() -> None:
            try:
                fn(self._stop)
            except BaseException as exc:  # surfaced by check() and stop()
                self._errors.append(exc)
                self._stop.set()

        return run

    def stop(self) -> None:
        """Stop every device and hang up the ports (idempotent)."""
        if not self.started:
            return
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads.clear()
        self.spindle.stop()
        for port in (self.robot_port, self.tc_port, self.force_port):
            port.close()
        self.started = False

    def check(self) -> None:
        """Re-raise an exception that stopped an emulated device."""
        if self._errors:
            raise RuntimeError("virtual cell device failed") from self._errors[0]

    @property
    def running(self) -> bool:
        return self.started and not self._stop.is_set()

    def __enter__(self) -> VirtualCell:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ where to connect
    @property
    def endpoints(self) -> dict[str, str]:
        """Device name -> what a driver opens (pty path or host:port)."""
        out = {
            "robot": self.robot_port.path,
            "spindle": f"127.0.0.1:{self.spindle.port}",
            "thermocouples": self.tc_port.path,
            "force": self.force_port.path,
        }
        if self.spindle.rtu_path:
            out["spindle_rtu"] = self.spindle.rtu_path
        return out

    def cell_config(self, rtu: bool = False) -> CellConfig:
        """The cell configuration with this virtual cell's ports (``rtu``: the spindle over RTU)."""
        if rtu and not self.spindle.rtu_path:
            raise RuntimeError("this virtual cell was started without spindle_rtu=True")
        cfg = self.config.with_endpoints(
            robot=self.robot_port.path,
            spindle=("127.0.0.1", self.spindle.port),
            thermocouples=self.tc_port.path,
            force=self.force_port.path,
            spindle_rtu=self.spindle.rtu_path if rtu else None,
        )
        if rtu:  # pseudo-terminals take no parity setting
            cfg = dataclasses.replace(cfg, spindle=dataclasses.replace(cfg.spindle, parity="N"))
        return cfg

    # ------------------------------------------------------------------ time and phase
    def now_s(self) -> float:
        """Virtual-cell time [s] (0 at start)."""
        return time.monotonic() - self.t0

    def sim_time(self, tau: float) -> float:
        """Scenario time at virtual-cell time ``tau`` (negative during the plunge)."""
        return tau - self.options.approach_s

    def phase(self, tau: float) -> str:
        t = self.sim_time(tau)
        if t < 0:
            return "PLUNGE"
        if t <= self.traverse_s:
            return "TRAVERSE"
        return "RETRACT"

    def in_contact(self, t_sim: float) -> bool:
        return 0.0 <= t_sim <= self.traverse_s

    def position_mm(self, tau: float) -> float:
        t = min(max(self.sim_time(tau), 0.0), self.traverse_s)
        return self.scenario.position_mm(t)

    def advance(self, tau: float) -> float:
        """Advance the plant to ``tau`` (not past the traverse); returns scenario time.

        Hold ``lock``.
        """
        t = min(self.sim_time(tau), self.traverse_s)
        if t > self.sim.t_s:
            self.sim.advance_to(t)
        return t

    def true_force_N(self) -> float:
        """True axial force now (0 out of contact). Hold ``lock``."""
        t = self.sim.t_s
        if not self.in_contact(self.sim_time(self.now_s())):
            return 0.0
        k = self.sim.k - 1
        return float(self.sim.op.F_N + self.sim.F_dev[k]) if t >= 0 else float(self.sim.op.F_N)

    # ------------------------------------------------------------------ faults
    def inject(
        self,
        kind: str,
        target: str,
        *,
        after_s: float = 0.0,
        duration_s: float = math.inf,
        count: int | None = None,
        value: float | None = None,
        code: int = 4,
        delay_s: float = 0.2,
    ) -> Fault:
        """Start a fault ``after_s`` from now (see :mod:`fswmpc.drivers.virtual.faults`)."""
        start = max(self.now_s(), 0.0) + after_s if self.started else after_s
        return self.faults.add(Fault(kind, target, start, duration_s, count, value, code, delay_s))

    def restore(self, fault: Fault | None = None) -> None:
        """End ``fault`` now (all if None): a cut link is restored, a frozen sensor thaws."""
        self.faults.clear(fault)


def stream_grid(t0: float, t1: float, rate_hz: float) -> np.ndarray:
    """The simulator's sample times ``j / rate - warm-up`` that lie in (t0, t1], any integer j."""
    j0 = math.floor((t0 + WARMUP_S) * rate_hz + 1e-9) + 1
    j1 = math.floor((t1 + WARMUP_S) * rate_hz + 1e-9)
    return np.arange(j0, j1 + 1) / rate_hz - WARMUP_S
