"""The ``[supervisor]`` section against the others: its limits against the operating point, the
``[weld]`` set-points, ``[limits]``, ``[material]`` and ``[cell]`` (docs/safety.md)."""

from __future__ import annotations

from fswmpc.recipe.material import MaterialParams
from fswmpc.recipe.sections import CellParams, Limits, OperatingPoint, WeldParams, _require
from fswmpc.recipe.supervisor import MAX_EXIT_MARGIN_S, MAX_RETRACT_S, MAX_SPINDLE_STOP_S, SupervisorParams


def check_supervisor_ranges(sup: SupervisorParams, limits: Limits, cell: CellParams, source: str) -> None:
    """The [supervisor] values whose range depends on other sections: each rule can still trip,
    and every exit step ends in bounded time (see :data:`fswmpc.recipe.supervisor.MAX_RETRACT_S`)."""
    periods = sup.unusable_window_s * cell.control_rate_hz
    _require(
        sup.unusable_max < periods,
        source,
        "[supervisor] unusable_max",
        f"{sup.unusable_max} periods are not fewer than the {periods:g} periods of unusable_window_s "
        f"({sup.unusable_window_s:g} s at [cell] control_rate_hz = {cell.control_rate_hz:g}): the count could "
        f"never exceed it; allowed: 1 <= unusable_max < {periods:g}",
    )
    ticks = 2.0 / cell.robot_rate_hz + cell.link_latency_s
    _require(
        sup.exit_margin_s >= ticks - 1e-9,
        source,
        "[supervisor] exit_margin_s",
        f"{sup.exit_margin_s:g} s is shorter than 2 robot update ticks plus the link latency ({ticks:g} s at [cell] "
        f"robot_rate_hz = {cell.robot_rate_hz:g}): a robot on time would be reported failed; "
        f"allowed: {ticks:g} <= exit_margin_s <= {MAX_EXIT_MARGIN_S:g} s",
    )
    travel = limits.z_max_mm - sup.z_clear_mm
    _require(
        travel / sup.retract_rate_mm_s <= MAX_RETRACT_S + 1e-9,
        source,
        "[supervisor] retract_rate_mm_s",
        f"{sup.retract_rate_mm_s:g} mm/s takes {travel / sup.retract_rate_mm_s:.3g} s to retract from [limits] "
        f"z_max_mm ({limits.z_max_mm:g} mm) to z_clear_mm ({sup.z_clear_mm:g} mm), longer than "
        f"{MAX_RETRACT_S:g} s; allowed: {travel / MAX_RETRACT_S:.3g} <= retract_rate_mm_s <= 50 mm/s",
    )
    _require(
        limits.rpm_max / sup.spindle_stop_rate_rpm_s <= MAX_SPINDLE_STOP_S + 1e-9,
        source,
        "[supervisor] spindle_stop_rate_rpm_s",
        f"{sup.spindle_stop_rate_rpm_s:g} rpm/s takes {limits.rpm_max / sup.spindle_stop_rate_rpm_s:.3g} s to stop "
        f"the spindle from [limits] rpm_max ({limits.rpm_max:g} rpm), longer than {MAX_SPINDLE_STOP_S:g} s; "
        f"allowed: {limits.rpm_max / MAX_SPINDLE_STOP_S:.4g} <= spindle_stop_rate_rpm_s <= 20000 rpm/s",
    )


def check_supervisor(
    sup: SupervisorParams,
    op: OperatingPoint,
    limits: Limits,
    cell: CellParams,
    mat: MaterialParams,
    weld: WeldParams,
    source: str,
) -> None:
    """Cross-checks of [supervisor] against the operating point, the [weld] set-points and the cell."""
    _check_temperatures(sup, op, mat, weld, source)
    _check_forces(sup, op, weld, source)
    _check_clearance_and_times(sup, limits, cell, source)
    check_supervisor_ranges(sup, limits, cell, source)


def _check_temperatures(
    sup: SupervisorParams, op: OperatingPoint, mat: MaterialParams, weld: WeldParams, source: str
) -> None:
    """T_max_degC above every temperature the weld asks for, T_degrade_degC between them."""
    T_set = max(p[1] for p in weld.T_ref_degC)
    # the highest temperature the weld asks for, and where it comes from
    T_top, T_top_is = max(
        (op.T_degC, f"the operating point ([operating_point] T_degC = {op.T_degC:g} degC)"),
        (T_set, f"the highest temperature set-point ([weld] T_ref_degC: {T_set:g} degC)"),
        key=lambda x: x[0],
    )
    where = "[supervisor] T_max_degC"
    _require(
        sup.T_max_degC > T_top,
        source,
        where,
        f"{sup.T_max_degC:g} degC is not above {T_top_is}; allowed: {T_top:g} < T_max_degC < "
        f"{mat.solidus_degC:g} degC (the {mat.name} solidus)",
    )
    _require(
        T_top < sup.T_degrade_degC < sup.T_max_degC,
        source,
        "[supervisor] T_degrade_degC",
        f"{sup.T_degrade_degC:g} degC is not between {T_top_is} and T_max_degC ({sup.T_max_degC:g} degC); "
        f"allowed: {T_top:g} < T_degrade_degC < {sup.T_max_degC:g} degC",
    )


def _check_forces(sup: SupervisorParams, op: OperatingPoint, weld: WeldParams, source: str) -> None:
    """Every force the weld asks for strictly between F_min_N and F_max_N."""
    F_lo = min(p[1] for p in weld.F_ref_N)
    F_hi = max(p[1] for p in weld.F_ref_N)
    _require(
        sup.F_min_N < sup.F_max_N,
        source,
        "[supervisor] F_min_N",
        f"{sup.F_min_N:g} N is not below F_max_N ({sup.F_max_N:g} N); allowed: F_min_N < F_max_N",
    )
    allowed = f"allowed: F_min_N < force set-points and operating point < F_max_N ({sup.F_min_N:g}..{sup.F_max_N:g} N)"
    for value, what in ((op.F_N, "[operating_point] F_N"), (F_lo, "[weld] F_ref_N"), (F_hi, "[weld] F_ref_N")):
        _require(
            value < sup.F_max_N,
            source,
            "[supervisor] F_max_N",
            f"{sup.F_max_N:g} N is not above {what} = {value:g} N; {allowed}",
        )
        _require(
            value > sup.F_min_N,
            source,
            "[supervisor] F_min_N",
            f"{sup.F_min_N:g} N is not below {what} = {value:g} N; {allowed}",
        )


def _check_clearance_and_times(sup: SupervisorParams, limits: Limits, cell: CellParams, source: str) -> None:
    """z_clear_mm above the shallowest z*; the step budget, the watchdog and the unusable window against
    the control period and the hold timeout."""
    _require(
        sup.z_clear_mm < limits.z_min_mm,
        source,
        "[supervisor] z_clear_mm",
        f"{sup.z_clear_mm:g} mm is not shallower than [limits] z_min_mm ({limits.z_min_mm:g} mm); "
        f"allowed: z_clear_mm < {limits.z_min_mm:g} mm",
    )
    Ts = 1.0 / cell.control_rate_hz
    _require(
        sup.step_budget_s < Ts,
        source,
        "[supervisor] step_budget_s",
        f"{sup.step_budget_s:g} s is not below the control period ({Ts:g} s at [cell] control_rate_hz = "
        f"{cell.control_rate_hz:g}); allowed: 0 < step_budget_s < {Ts:g} s",
    )
    _require(
        sup.watchdog_s >= 2 * Ts,
        source,
        "[supervisor] watchdog_s",
        f"{sup.watchdog_s:g} s is shorter than 2 control periods ({2 * Ts:g} s at [cell] control_rate_hz = "
        f"{cell.control_rate_hz:g}); allowed: {2 * Ts:g} <= watchdog_s <= 5 s",
    )
    _require(
        sup.unusable_window_s > sup.hold_timeout_s,
        source,
        "[supervisor] unusable_window_s",
        f"{sup.unusable_window_s:g} s is not longer than hold_timeout_s ({sup.hold_timeout_s:g} s); "
        f"allowed: {sup.hold_timeout_s:g} < unusable_window_s <= 60 s",
    )
