"""The emulated spindle servo drive: a real pymodbus server on 127.0.0.1.

It serves the register map of the cell configuration (so the driver is tested
against the same map it is configured with): speed feedback, torque, status
word and trip code, refreshed from the plant on every request.

Torque is an EMULATION, not a model any controller uses: the simulator has no
spindle torque, so the drive reports the sliding-friction torque of a flat
shoulder, ``M = M_idle + 2/3 mu F R`` (mu = ``friction_coeff``, R = shoulder
radius, F = true axial force; 10 N m at 4 kN with the defaults), which follows
the force and the softening near the solidus but nothing else.

RTU (optional) runs over a pair of pseudo-terminals joined by a relay thread
(a null-modem cable); pseudo-terminals refuse parity settings, so that line
is 8N1 whatever the cell file says (:meth:`VirtualCell.cell_config` sets it).

The speed register reads what the robot applies (:meth:`VirtualCell.applied`:
the host's commands, then the exit ramps); the running bit is clear at 0 rpm.

Faults: ``modbus_exception`` answers with the exception code, ``modbus_timeout``
and ``cut`` send no reply, ``trip`` sets the trip bit and code, ``freeze:torque``
sticks the torque register, ``slip:spindle`` reads the speed ``value`` rpm
(default 300) below the applied speed (not below 0).
"""

from __future__ import annotations

import asyncio
import logging
import threading

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from fswmpc.drivers.config import RegisterSpec
from fswmpc.drivers.virtual.pty import PtyPort
from fswmpc.drivers.virtual.state import CellState

_TABLE_OF_FC = {3: "holding", 4: "input"}


def encode_register(spec: RegisterSpec, value: float) -> list[int]:
    """Engineering value -> register words as the drive would hold them (saturating)."""
    raw = int(round(value / spec.scale))
    bits = 32 if spec.type.endswith("32") else 16
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if spec.type.startswith("int") else (0, (1 << bits) - 1)
    raw = max(lo, min(hi, raw)) & ((1 << bits) - 1)
    if bits == 16:
        return [raw]
    words = [(raw >> 16) & 0xFFFF, raw & 0xFFFF]
    return words if spec.word_order == "big" else words[::-1]


class VirtualSpindleDrive:
    """pymodbus server thread plus the drive's state (updated by the plant step)."""

    def __init__(self, cell: CellState, port: int = 0, rtu: bool = False):
        self.cell = cell
        self.cfg = cell.config.spindle
        self.requested_port = port
        self.rtu = rtu
        self.port = 0
        self.rtu_path: str | None = None
        self._state_lock = threading.Lock()
        self._state = {"speed": cell.sim.op.rpm, "torque": cell.options.idle_torque_Nm, "tau": 0.0}
        n = {
            t: 1
            + max(
                (r.address + r.n_registers for r in self.cfg.registers.values() if r.table == t),
                default=1,
            )
            for t in _TABLE_OF_FC.values()
        }
        self.n_registers = n
        self._loop: asyncio.AbstractEventLoop | None = None
        self._servers: list = []
        self._thread: threading.Thread | None = None
        self._relay: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.requests = 0
        self.unanswered = 0

    # ------------------------------------------------------------------ state
    def update(self, tau: float, rpm: float, F_N: float) -> None:
        o = self.cell.options
        torque = (
            o.idle_torque_Nm + 2.0 / 3.0 * o.friction_coeff * max(F_N, 0.0) * o.shoulder_radius_mm * 1e-3
            if rpm > 0.0
            else 0.0  # a stopped spindle
        )
        with self._state_lock:
            self._state = {"speed": rpm, "torque": torque, "tau": tau}

    def registers(self, tau: float) -> dict[str, list[int]]:
        """Both register tables as they stand at ``tau`` (faults applied)."""
        faults = self.cell.faults
        with self._state_lock:
            st = dict(self._state)
        frozen = faults.find("freeze", "torque", tau)
        if frozen is not None:
            if frozen.captured is None:
                frozen.captured = st["torque"] if frozen.fault.value is None else float(frozen.fault.value)
            st["torque"] = frozen.captured
        bits = self.cfg.status_bits
        trip = faults.find("trip", "spindle", tau)
        status = (1 << bits.ready) | ((1 << bits.running) if st["speed"] > 0 else 0)
        slip = faults.find("slip", "spindle", tau)
        if slip is not None:
            st["speed"] = max(st["speed"] - (300.0 if slip.fault.value is None else slip.fault.value), 0.0)
        if trip is not None:
            status = (status & ~(1 << bits.ready)) | (1 << bits.tripped)
        values = {
            "speed": st["speed"],
            "torque": st["torque"],
            "status": status,
            "trip_code": trip.fault.code if trip else 0,
        }
        tables = {t: [0] * n for t, n in self.n_registers.items()}
        for name, spec in self.cfg.registers.items():
            words = encode_register(spec, values[name])
            tables[spec.table][spec.address : spec.address + len(words)] = words
        return tables

    # ------------------------------------------------------------------ pymodbus hooks
    async def _action(self, func_code, start_address, address, count, registers, set_values):
        tau = self.cell.now_s()
        self.requests += 1
        exc = self.cell.faults.find("modbus_exception", "spindle", tau)
        if exc is not None:
            return ExcCodes(exc.fault.code)
        table = _TABLE_OF_FC.get(func_code)
        if table is None:
            return ExcCodes.ILLEGAL_FUNCTION
        if set_values is not None:
            return ExcCodes.ILLEGAL_ADDRESS  # the emulated drive's registers are read-only
        registers[:] = self.registers(tau)[table][: len(registers)]
        return None

    def _trace_packet(self, sending: bool, data: bytes) -> bytes:
        if sending:
            tau = self.cell.now_s()
            faults = self.cell.faults
            if faults.find("modbus_timeout", "spindle", tau) or faults.find("cut", "spindle", tau):
                self.unanswered += 1
                return b""
        return data

    def _device(self) -> SimDevice:
        bits = [SimData(0, count=1, datatype=DataType.BITS)]
        return SimDevice(
            self.cfg.device_id,
            simdata=(
                bits,
                [SimData(0, count=1, datatype=DataType.BITS)],
                [SimData(0, count=self.n_registers["holding"], datatype=DataType.REGISTERS)],
                [SimData(0, count=self.n_registers["input"], datatype=DataType.REGISTERS)],
            ),
            action=self._action,
        )

    # ------------------------------------------------------------------ life cycle
    def start(self) -> None:
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
        if self.rtu:
            self._rtu_server_side = PtyPort()
            self._rtu_client_side = PtyPort()
            self.rtu_path = self._rtu_client_side.path
        self._thread = threading.Thread(target=self._serve, name="vcell-spindle", daemon=True)
        self._thread.start()
        if not self._ready.wait(5.0):
            raise RuntimeError("virtual spindle drive did not start")
        if self._error is not None:
            raise RuntimeError(f"virtual spindle drive failed to start: {self._error}") from self._error
        if self.rtu:
            self._relay = threading.Thread(target=self._null_modem, name="vcell-rtu-relay", daemon=True)
            self._relay.start()

    def _serve(self) -> None:
        async def main() -> None:
            self._loop = asyncio.get_running_loop()
            tcp = ModbusTcpServer(
                self._device(),
                address=("127.0.0.1", self.requested_port),
                trace_packet=self._trace_packet,
            )
            await tcp.serve_forever(background=True)
            self._servers.append(tcp)
            self.port = tcp.transport.sockets[0].getsockname()[1]
            if self.rtu:
                rtu = ModbusSerialServer(
                    self._device(),
                    port=self._rtu_server_side.path,
                    baudrate=self.cfg.baudrate,
                    parity="N",
                    stopbits=self.cfg.stopbits,
                    trace_packet=self._trace_packet,
                )
                await rtu.serve_forever(background=True)
                self._servers.append(rtu)
            self._ready.set()
            await asyncio.gather(*(s.serving for s in self._servers))

        try:
            asyncio.run(main())
        except BaseException as exc:
            self._error = exc
            self._ready.set()

    def _null_modem(self) -> None:
        """Bytes between the RTU server's pty and the client's pty (a null-modem cable)."""
        import select

        a, b = self._rtu_server_side, self._rtu_client_side
        stop = self.cell.stop_event
        while not stop.is_set():
            r, _, _ = select.select([a.master, b.master], [], [], 0.05)
            for src, dst in ((a, b), (b, a)):
                if src.master in r:
                    data = src.read()
                    if data and not self.cell.faults.find("cut", "spindle", self.cell.now_s()):
                        dst.write(data)

    def stop(self) -> None:
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            for srv in self._servers:
                fut = asyncio.run_coroutine_threadsafe(srv.shutdown(), self._loop)
                try:
                    fut.result(timeout=2.0)
                except Exception:
                    pass
            self._thread.join(timeout=2.0)
        if self._relay is not None:
            self._relay.join(timeout=1.0)
        if self.rtu:
            self._rtu_server_side.close()
            self._rtu_client_side.close()
