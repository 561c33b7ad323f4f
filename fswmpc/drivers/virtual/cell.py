"""The virtual weld cell: emulated devices on real OS interfaces, paced by the wall clock.

Behind the devices is the simulator's plant (:class:`fswmpc.models.simulated_cell.SimulatedCell`),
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
``approach_s``), then the exit: ``RETRACT`` while the robot program retracts
the tool and stops the spindle, ``IDLE`` once both are done. The exit starts
with the host's first ``RET`` or ``SPN`` (docs/protocols/robot.md), or, if the
host never sends one, with the robot program's own safe stop at the end of the
traverse or when its watchdog fires. The plunge and dwell transients
themselves are not emulated (the simulator starts on the traverse at its
operating point).

Contact: the tool is in the plate from scenario time 0 until
:attr:`VirtualCell.contact_end_s`: the end of the traverse, or the robot tick
at which the applied z* crosses the plate surface (``surface_z_mm``: by
default where the linear force model reaches 0 N), whichever comes first.
Until then the plant receives what the robot applies (host commands, then the
exit ramps); after it the sensors stream out-of-contact values.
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
from fswmpc.drivers.virtual.robot_program import VirtualRobot
from fswmpc.drivers.virtual.spindle import VirtualSpindleDrive
from fswmpc.drivers.virtual.streams import VirtualStreams
from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.phases import RobotPhase
from fswmpc.realtime import FrozenHeap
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
    robot_watchdog_s: float = 1.0  # robot flags the host link lost (and stops safely) after this
    step_s: float = 0.004  # pacing step of the plant and the sensor streams
    # The robot program's exit (docs/protocols/robot.md): largest rates it accepts in RET / SPN,
    # and its own safe stop (end of the traverse without a host exit, watchdog).
    robot_max_retract_rate_mm_s: float = 100.0
    robot_max_spindle_rate_rpm_s: float = 20000.0
    clear_z_mm: float = 0.0  # clearance of the program's own safe stop
    retract_rate_mm_s: float = 5.0
    spindle_stop_rate_rpm_s: float = 1000.0
    # Plate surface [mm]: the tool leaves the plate once the applied z* <= surface_z_mm (shallower).
    # None: where the linear force model reaches 0 N (operating z - F / K_F; 2.5 mm shipped).
    surface_z_mm: float | None = None
    # Position along the seam where the traverse starts [mm]: the robot reports positions from here.
    start_mm: float = 0.0

    def __post_init__(self) -> None:
        if self.approach_s < 0 or (self.traverse_s is not None and self.traverse_s <= 0):
            raise ValueError("approach_s must be >= 0 and traverse_s > 0")
        if not 0.0005 <= self.step_s <= 0.02:
            raise ValueError("step_s must lie in 0.5..20 ms")
        rates = (
            self.robot_max_retract_rate_mm_s,
            self.robot_max_spindle_rate_rpm_s,
            self.retract_rate_mm_s,
            self.spindle_stop_rate_rpm_s,
        )
        if not all(r > 0 and math.isfinite(r) for r in rates):
            raise ValueError("robot exit rates must be finite and > 0")


class VirtualCell:
    """Robot, spindle drive, thermocouple receiver and force ADC of one simulated weld.

    Use as a context manager (or ``start()`` / ``stop()``); ``endpoints`` and
    :meth:`config` tell drivers where to connect; :meth:`inject` scripts faults.
    :meth:`applied` is what the robot applies, :attr:`contact_end_s` when the
    tool leaves the plate; ``robot`` (the :class:`~fswmpc.drivers.virtual.robot_program.VirtualRobot`)
    records what reached it and its exit (``received``, ``exit_log``, ``retracted_at``,
    ``spindle_stopped_at``, ``program_stop``).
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
        self.lock = threading.RLock()  # guards self.sim, contact_end_s and the robot program
        #: scenario time the tool leaves the plate (moved earlier by a retract; hold ``lock``)
        self.contact_end_s = self.traverse_s
        op = self.sim.op
        self.surface_z_mm = (
            op.z_mm - op.F_N / recipe.plant.K_F if options.surface_z_mm is None else options.surface_z_mm
        )
        self.robot = None  # the VirtualRobot, from start()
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
        self._frozen = FrozenHeap()  # the devices' threads: no long collector pause while serving
        try:
            self.spindle.start()
            self.streams.step(self.now_s())  # the drive's registers hold plant values from the start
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
        try:
            self._stop.set()
            for th in self._threads:
                th.join(timeout=2.0)
            self._threads.clear()
            self.spindle.stop()
            for port in (self.robot_port, self.tc_port, self.force_port):
                port.close()
        finally:
            self.started = False
            self._frozen.release()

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
    @property
    def stop_event(self) -> threading.Event:
        """Set when the cell stops: the devices' threads end on it."""
        return self._stop

    def now_s(self) -> float:
        """Virtual-cell time [s] (0 at start)."""
        return time.monotonic() - self.t0

    def sim_time(self, tau: float) -> float:
        """Scenario time at virtual-cell time ``tau`` (negative during the plunge)."""
        return tau - self.options.approach_s

    def phase(self, tau: float) -> RobotPhase:
        """The weld phase the robot program reports at ``tau``."""
        t = self.sim_time(tau)
        if self.robot is not None:
            with self.lock:
                return self.robot.phase_at(t)
        if t < 0:
            return RobotPhase.PLUNGE
        return RobotPhase.TRAVERSE if t <= self.traverse_s else RobotPhase.RETRACT

    def in_contact(self, t_sim: float) -> bool:
        return 0.0 <= t_sim <= self.contact_end_s

    def position_mm(self, tau: float) -> float:
        """Position along the weld path; it stops where the robot program left host control."""
        end = self.traverse_s
        exit_ = self.robot.exit if self.robot is not None else None
        if exit_ is not None:
            end = min(end, max(exit_.t0, 0.0))
        t = min(max(self.sim_time(tau), 0.0), end)
        return self.options.start_mm + self.scenario.position_mm(t)

    def applied(self, tau: float | None = None) -> tuple[float, float]:
        """What the robot applies at ``tau`` (default now): (rpm, z* mm).

        The one source of the applied values: the robot's ACK and HB frames and
        the spindle drive's speed register both report these.
        """
        tau = self.now_s() if tau is None else tau
        with self.lock:
            self.advance(tau)
            if self.robot is None:
                return self.sim.applied
            return self.robot.applied_at(self.sim_time(tau))

    def advance(self, tau: float) -> float:
        """Run the robot program's ticks to ``tau`` and the plant to ``tau``, not past the contact.

        Returns the scenario time the plant is at. Hold ``lock``.
        """
        t = self.sim_time(tau)
        if self.robot is not None:
            # ticks first (an exit ramp reaches the plant before the plant passes its tick);
            # one plant sample ahead, as the plant rounds to whole samples
            self.robot.run_ticks(t + self.sim.dt)
        t = min(t, self.contact_end_s)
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
        noise: float = 0.0,
    ) -> Fault:
        """Start a fault ``after_s`` from now (see :mod:`fswmpc.drivers.virtual.faults`)."""
        start = max(self.now_s(), 0.0) + after_s if self.started else after_s
        return self.faults.add(Fault(kind, target, start, duration_s, count, value, code, delay_s, noise))

    def restore(self, fault: Fault | None = None) -> None:
        """End ``fault`` now (all if None): a cut link is restored, a frozen sensor thaws."""
        self.faults.clear(fault)
