"""Device drivers of the weld cell and the virtual cell that speaks the same protocols.

Interfaces and errors: :mod:`fswmpc.drivers.interfaces`; protocols (pure
parsers/encoders over bytes): :mod:`~fswmpc.drivers.robot_protocol`,
:mod:`~fswmpc.drivers.thermocouple_protocol`, :mod:`~fswmpc.drivers.force_protocol`;
drivers: :class:`~fswmpc.drivers.robot.SerialRobotLink`,
:class:`~fswmpc.drivers.spindle.ModbusSpindleDrive`,
:class:`~fswmpc.drivers.thermocouples.ThermocoupleReceiver`,
:class:`~fswmpc.drivers.dynamometer.Dynamometer`; configuration:
:mod:`fswmpc.drivers.config`; virtual cell: :mod:`fswmpc.drivers.virtual`.
"""
