"""The safety table: every condition the live weld supervises, its response, its timing, its test.

One table, read by the supervisor (its reasons carry the row's code), by the
exit sequence, by ``docs/safety.md`` (generated from it, checked by a test)
and by the fault-injection tests (each row names the test that shows it).
Timings name the ``[supervisor]`` keys of the recipe (or the cell file's
``[robot]`` keys) that set them.

Responses:

* ``disarmed`` -- the loops never close; the exit sequence runs.
* ``exit`` -- the loops stop and the exit sequence runs (no fault).
* ``abort`` -- the loops stop, the exit sequence runs, the supervisor latches
  ``faulted`` until an explicit reset.
* ``hold`` -- the commands stay where they are this period (the robot is
  still fed); counted as an unusable period.
* ``degrade`` -- the weld goes on with a restriction (speed cap, or the
  paper's controller instead of the chosen one).
"""

from __future__ import annotations

from dataclasses import dataclass

RESPONSES = ("disarmed", "exit", "abort", "hold", "degrade")


@dataclass(frozen=True)
class Rule:
    code: str
    condition: str
    response: str
    timing: str
    # the test that shows the row: a function of tests/test_safety_cell.py (through the virtual cell),
    # or ``test_runtime.py::name`` for a response that needs no real port (in virtual time)
    test: str


RULES: tuple[Rule, ...] = (
    Rule(
        "S01",
        "start-up check failed: drive not ready, tripped, not running or not read; robot not in TRAVERSE "
        "or not hearing the host; robot link down; sensor unusable or outside the process window",
        "disarmed",
        "checked once before the loops close",
        "test_startup_check_keeps_the_cell_disarmed",
    ),
    Rule(
        "S02",
        "operator stop: SIGINT (Ctrl-C), SIGTERM, any other signal that would end the process (SIGHUP: the "
        "terminal closed, SIGQUIT, SIGUSR1/2, SIGALRM, the real-time signals, ...: stop_signals() in "
        "fswmpc/runtime/procedure.py), or a stop request",
        "exit",
        "at the next control period (<= 1 period)",
        "test_runtime.py::test_operator_stop_runs_the_exit_sequence",
    ),
    Rule(
        "S03",
        "end of the weld (traverse time reached)",
        "exit",
        "at the first period past the weld duration",
        "test_completed_weld_retracts_then_stops_the_spindle",
    ),
    Rule(
        "S04",
        "exception in the loop, a driver or the log (anything not covered below)",
        "abort",
        "at once",
        "test_runtime.py::test_exception_in_a_driver_aborts_with_the_exit_sequence",
    ),
    Rule(
        "S05",
        "control loop stalled: no period completed for watchdog_s",
        "abort",
        "watchdog_s (0.5 s), run by an independent watchdog thread",
        "test_stalled_loop_is_stopped_by_the_watchdog",
    ),
    Rule(
        "R01",
        "robot link lost: no robot frame for link_timeout_s, or the port failed",
        "abort",
        "at once once the driver declares it lost (link_timeout_s = 1.0 s)",
        "test_robot_link_cut_aborts",
    ),
    Rule(
        "R02",
        "the robot does not hear the host (host_link_ok = 0 in its frames)",
        "abort",
        "at once; when the host's frames stop reaching the robot its acknowledgements stop first (R04), "
        "and the robot's own watchdog stops the cell after 1 s",
        "test_robot_not_hearing_the_host_aborts",
    ),
    Rule(
        "R03",
        "robot phase other than TRAVERSE",
        "abort",
        "at once",
        "test_robot_leaving_traverse_aborts",
    ),
    Rule(
        "R04",
        "command acknowledgement lost, late (after ack_timeout_s) or refused (NAK)",
        "hold",
        "hold at the first; abort when no command has been acknowledged for ack_abort_s (0.3 s)",
        "test_lost_acknowledgements_hold_then_abort",
    ),
    Rule(
        "R05",
        "following error: |z* sent - z* applied| > z_follow_mm or |w* sent - w* applied| > rpm_follow",
        "abort",
        "after follow_s (0.3 s) of continuous error",
        "test_following_error_aborts",
    ),
    Rule(
        "R06",
        "the robot acknowledges commands but applies none: its reported applied command is none the host sent"
        " within the command path's lag (link both ways, a robot tick, two control periods, 0.25 s), while"
        " within R05's tolerances (a larger difference is R05's)",
        "abort",
        "after residual_hold_s (0.25 s) of it, counted only while the robot acknowledges",
        "test_redundancy.py::test_a_robot_that_acknowledges_but_stops_applying_aborts",
    ),
    Rule(
        "D01",
        "spindle drive tripped or not ready",
        "abort",
        "at the first drive reading that says so (drive polled at 5 Hz)",
        "test_drive_trip_aborts",
    ),
    Rule(
        "D02",
        "spindle drive unreadable: link cut, timeouts, exception replies",
        "degrade",
        "degraded from the first failed poll; abort when the newest reading is older than drive_stale_s (1.0 s)",
        "test_drive_link_cut_degrades_then_aborts",
    ),
    Rule(
        "D03",
        "robot's applied speed and the drive's speed differ by more than drive_follow_rpm",
        "abort",
        "after follow_s (0.3 s)",
        "test_drive_speed_mismatch_aborts",
    ),
    Rule(
        "D04",
        "spindle torque above torque_max_Nm",
        "abort",
        "at the first drive reading above it",
        "test_torque_over_limit_aborts",
    ),
    Rule(
        "P01",
        "axial force above F_max_N, saturated reading or not",
        "abort",
        "at the first period whose revolution average is above it (a saturated reading below it is held, P06)",
        "test_force_over_ceiling_aborts_at_once",
    ),
    Rule(
        "P02",
        "axial force below F_min_N: the tool lost contact",
        "abort",
        "at once",
        "test_loss_of_contact_aborts",
    ),
    Rule(
        "P03",
        "probe temperature above T_max_degC",
        "abort",
        "at once; the exit sequence ramps the spindle down at rpm_rate before retracting",
        "test_over_temperature_ramps_down_and_aborts",
    ),
    Rule(
        "P04",
        "probe temperature above T_degrade_degC (toward the solidus)",
        "degrade",
        "at once: the spindle speed may not rise; lifted 5 degC below T_degrade_degC",
        "test_hot_weld_degrades_with_a_speed_cap",
    ),
    Rule(
        "P05",
        "implausible jump: |dF| > F_jump_N or |dT| > T_jump_degC against the last accepted reading",
        "hold",
        "at once; then as P06",
        "test_implausible_force_jump_is_held",
    ),
    Rule(
        "P06",
        "sensor unusable: open, frozen, stale or non-finite thermocouple; stale, frozen or saturated force;"
        " any one channel (probe, shoulder, force) whose average stays bit-identical for frozen_s",
        "hold",
        "hold at once; abort after hold_timeout_s (0.5 s) unusable in a row",
        "test_lasting_sensor_fault_holds_then_aborts",
    ),
    Rule(
        "P07",
        "repeated unusable periods: more than unusable_max (12) within unusable_window_s (2 s)",
        "abort",
        "at the period that exceeds the count (one good period does not reset it)",
        "test_flapping_force_signal_aborts",
    ),
    Rule(
        "P08",
        "the probe temperature does not follow the model of the applied commands (analytical redundancy,"
        " fswmpc/runtime/redundancy.py): it moves less than the least a healthy plant of the recipe's"
        " [uncertainty] moves with them by stuck_T_degC while it stays within its noise band flat_T_degC (stuck, even"
        " with noise on it), or its residual moves more than such a plant's and a disturbance of residual_heat_rpm"
        " allow (drifting) within residual_window_s",
        "abort",
        "after residual_hold_s (0.25 s) of it; the exit sequence ramps the spindle down at rpm_rate before retracting",
        "test_redundancy.py::test_a_thermocouple_stuck_with_noise_aborts_before_the_true_temperature_passes_T_max",
    ),
    Rule(
        "P09",
        "probe and shoulder thermocouples disagree: their difference moved more than shoulder_follow_degC within"
        " residual_window_s (they sit in one tool and move together)",
        "abort",
        "after residual_hold_s (0.25 s) of it; the exit sequence ramps the spindle down at rpm_rate before retracting",
        "test_redundancy.py::test_a_probe_stuck_with_noise_disagrees_with_the_shoulder",
    ),
    Rule(
        "P10",
        "the axial force does not follow the model of the applied z*: it stays within flat_F_N while a healthy"
        " plant moves by stuck_F_N (stuck), or its residual moves more than such a plant's and a surface of"
        " residual_surface_mm allow (drifting) within residual_window_s",
        "abort",
        "after residual_hold_s (0.25 s) of it",
        "test_redundancy.py::test_a_drifting_force_sensor_aborts_before_the_true_temperature_passes_T_max",
    ),
    Rule(
        "C01",
        "the controller raises or returns a non-finite command",
        "degrade",
        "the same period: the paper's integral controller takes over bumplessly; abort if it fails too",
        "test_runtime.py::test_failing_controller_degrades_to_the_paper_controller_bumplessly",
    ),
    Rule(
        "C02",
        "the controller overruns step_budget_s (30 ms) overrun_max (3) times in a row",
        "degrade",
        "at the overrun_max-th overrun: the paper's integral controller takes over bumplessly",
        "test_runtime.py::test_failing_controller_degrades_to_the_paper_controller_bumplessly",
    ),
    Rule(
        "C03",
        "a control period starts late (the machine stalled)",
        "degrade",
        "missed periods are skipped, never caught up; every command is rate-limited per wall second",
        "test_runtime.py::test_late_period_is_skipped_not_burst",
    ),
)

RULE = {r.code: r for r in RULES}


def reason(code: str, text: str) -> str:
    """A reason as the supervisor reports it: the row code first, then what happened."""
    if code not in RULE:
        raise KeyError(f"no safety rule {code!r}")
    return f"{code} {text}"


def markdown_table() -> str:
    """The table of docs/safety.md (generated here, so doc and code cannot drift apart)."""
    lines = ["| code | condition | response | timing | test |", "| --- | --- | --- | --- | --- |"]
    for r in RULES:
        lines.append(f"| {r.code} | {r.condition} | {r.response} | {r.timing} | `{r.test}` |")
    return "\n".join(lines)


def supervisor_keys_markdown() -> str:
    """The ``[supervisor]`` keys of the recipe with their defaults (the second table of docs/safety.md)."""
    import dataclasses

    from fswmpc.recipe import SupervisorParams

    lines = ["| key | default | unit | meaning |", "| --- | --- | --- | --- |"]
    for f in dataclasses.fields(SupervisorParams):
        m = f.metadata
        lines.append(f"| `{f.name}` | {f.default:g} | {m.get('unit', '')} | {m.get('doc', '')} |")
    return "\n".join(lines)


def regenerate_doc(path) -> bool:
    """Rewrite the two generated tables of ``docs/safety.md`` in place; True if the file changed.

    Each table is found by its header row and replaced up to the first line that is not a table row,
    so the prose around them stays as written: ``python -m fswmpc.runtime.safety docs/safety.md``.
    """
    from pathlib import Path

    p = Path(path)
    lines = p.read_text().split("\n")
    for table in (markdown_table(), supervisor_keys_markdown()):
        header = table.split("\n", 1)[0]
        start = lines.index(header)
        end = start
        while end < len(lines) and lines[end].startswith("|"):
            end += 1
        lines[start:end] = table.split("\n")
    text = "\n".join(lines)
    changed = text != p.read_text()
    p.write_text(text)
    return changed


if __name__ == "__main__":
    import sys

    print("changed" if regenerate_doc(sys.argv[1] if len(sys.argv) > 1 else "docs/safety.md") else "unchanged")
