"""Every bad input to the command line: one line on stderr naming the field, exit status 2, no traceback.

The real CLI (:func:`fswmpc.cli.main`) runs in-process over a table of bad
recipes, cell files, step-test programs, logs and arguments. Each case
builds its input files in a temporary directory and names the words the one
error line must contain (the file or option, the ``[section] key``, what is
wrong or what is allowed).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable
from pathlib import Path

import pytest
import tomli_w

from fswmpc.cli import main
from fswmpc.commands.common import CLIError, check_duration, check_seed
from fswmpc.drivers.config import default_cell_path
from fswmpc.recipe import default_recipe_path, recipe_text
from fswmpc.schema import MAX_TOML_BYTES, load_toml

PNG = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x06\x00\x00\x00\x1f\x15\xc4\x89"
RANDOM = bytes((i * 167 + 13) % 256 for i in range(4096))  # fixed "random" bytes, not UTF-8, with NULs
NOISE = bytes(1 + (i * 167 + 13) % 255 for i in range(4096))  # no NUL: fails as UTF-8
LOG_HEADER = "t_s,rpm_cmd,z_cmd_mm,T_probe_degC,F_N\n"


def run(capsys, argv: list[str]) -> tuple[int, str, str]:
    """``fswmpc ARGV`` in-process: (exit status, stdout, stderr); argparse errors exit via SystemExit."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------- input files


def _merge(base: dict, changes: dict) -> dict:
    """``base`` with ``changes`` merged table by table; a value None deletes the key."""
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def recipe(**changes) -> Callable[[Path], Path]:
    """A recipe file: the paper's with ``changes`` ({section: {key: value}})."""

    def make(tmp: Path) -> Path:
        path = tmp / "bad_recipe.toml"
        path.write_text(tomli_w.dumps(_merge(load_toml(default_recipe_path()), changes)))
        return path

    return make


def recipe_text_with(old: str, new: str) -> Callable[[Path], Path]:
    """The paper's recipe file with one piece of text replaced (for what tomli_w cannot write)."""

    def make(tmp: Path) -> Path:
        text = recipe_text()
        assert old in text
        path = tmp / "bad_recipe.toml"
        path.write_text(text.replace(old, new, 1))
        return path

    return make


def cell(**changes) -> Callable[[Path], Path]:
    """A cell file: the shipped one with ``changes``."""

    def make(tmp: Path) -> Path:
        path = tmp / "bad_cell.toml"
        path.write_text(tomli_w.dumps(_merge(load_toml(default_cell_path()), changes)))
        return path

    return make


def raw(name: str, data: bytes) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        path = tmp / name
        path.write_bytes(data)
        return path

    return make


def text(name: str, content: str) -> Callable[[Path], Path]:
    return raw(name, content.encode())


def oversized(name: str, size: int) -> Callable[[Path], Path]:
    """A sparse file of ``size`` bytes (no disk space, instant)."""

    def make(tmp: Path) -> Path:
        path = tmp / name
        with path.open("wb") as fh:
            fh.truncate(size)
        return path

    return make


def directory(name: str) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        path = tmp / name
        path.mkdir()
        return path

    return make


def missing(name: str) -> Callable[[Path], Path]:
    return lambda tmp: tmp / name


def _log_rows(n: int = 12) -> str:
    return "".join(f"{0.05 * k:.2f},2000,10.5,550,4000\n" for k in range(n))


def program(**program_changes) -> Callable[[Path], Path]:
    table = {"duration_s": 5.0, "rpm": [[0.0, 2000.0], [5.0, 2000.0]], "z_mm": [[0.0, 10.5], [5.0, 10.5]]}
    return text("bad_program.toml", tomli_w.dumps({"program": {**table, **program_changes}}))


# ----------------------------------------------------------------------------- the table
#
# (id, argv with FILE where the built file goes, file builder or None, words the error line must contain)

R = ["recipe", "check", "FILE"]  # the cheapest command that loads a recipe
CELL = ["cell", "--config", "FILE"]  # reads the cell file before starting any device
LOG = ["identify", "FILE"]
SIM = ["simulate", "--scenario", "fig21"]

CASES = [
    # --- 1. recipe cross-checks
    (
        "T_max_below_op",
        R,
        recipe(supervisor={"T_max_degC": 549.0}, weld={"T_ref_degC": [[0.0, 540.0]]}),
        ["bad_recipe.toml", "[supervisor] T_max_degC", "operating point", "allowed"],
    ),
    (
        "T_max_at_op",
        R,
        recipe(supervisor={"T_max_degC": 550.0}, weld={"T_ref_degC": [[0.0, 540.0]]}),
        ["[supervisor] T_max_degC", "[operating_point] T_degC = 550"],
    ),
    (
        "T_max_below_setpoint",
        R,
        recipe(supervisor={"T_max_degC": 558.0}),
        ["[supervisor] T_max_degC", "[weld] T_ref_degC: 560", "allowed: 560 < T_max_degC"],
    ),
    ("T_max_at_setpoint", R, recipe(supervisor={"T_max_degC": 560.0}), ["[supervisor] T_max_degC", "560"]),
    (
        "T_degrade_below_setpoint",
        R,
        recipe(supervisor={"T_degrade_degC": 559.0}),
        ["[supervisor] T_degrade_degC", "allowed: 560 < T_degrade_degC < 575"],
    ),
    (
        "T_degrade_above_T_max",
        R,
        recipe(supervisor={"T_degrade_degC": 576.0}),
        ["[supervisor] T_degrade_degC", "T_max_degC (575 degC)"],
    ),
    (
        "T_degrade_below_op",
        R,
        recipe(supervisor={"T_degrade_degC": 549.0}, weld={"T_ref_degC": [[0.0, 540.0]]}),
        ["[supervisor] T_degrade_degC", "operating point"],
    ),
    (
        "F_ref_above_F_max",
        R,
        recipe(weld={"F_ref_N": [[0.0, 4000.0], [10.0, 9500.0]]}),
        ["[supervisor] F_max_N", "[weld] F_ref_N = 9500 N", "allowed"],
    ),
    (
        "F_ref_below_F_min",
        R,
        recipe(weld={"F_ref_N": [[0.0, 4000.0], [10.0, 900.0]]}),
        ["[supervisor] F_min_N", "[weld] F_ref_N = 900 N"],
    ),
    ("F_ref_at_F_max", R, recipe(weld={"F_ref_N": [[0.0, 9000.0]]}), ["[supervisor] F_max_N", "9000"]),
    ("F_op_at_F_min", R, recipe(supervisor={"F_min_N": 4000.0}), ["[supervisor] F_min_N", "[operating_point] F_N"]),
    ("F_op_above_F_max", R, recipe(supervisor={"F_max_N": 3500.0}), ["[supervisor] F_max_N", "[operating_point] F_N"]),
    (
        "z_clear_at_z_min",
        R,
        recipe(supervisor={"z_clear_mm": 7.0}),
        ["[supervisor] z_clear_mm", "shallower than [limits] z_min_mm", "allowed: z_clear_mm < 7 mm"],
    ),
    ("z_clear_deeper", R, recipe(supervisor={"z_clear_mm": 15.0}), ["[supervisor] z_clear_mm"]),
    (
        "step_budget_at_period",
        R,
        recipe(supervisor={"step_budget_s": 0.05}),
        ["[supervisor] step_budget_s", "control period (0.05 s"],
    ),
    (
        "step_budget_faster_cell",
        R,
        recipe(cell={"control_rate_hz": 40.0}),
        ["[supervisor] step_budget_s", "control_rate_hz = 40"],
    ),
    (
        "watchdog_one_period",
        R,
        recipe(supervisor={"watchdog_s": 0.05}),
        ["[supervisor] watchdog_s", "2 control periods"],
    ),
    (
        "unusable_window_at_hold",
        R,
        recipe(supervisor={"unusable_window_s": 0.5}),
        ["[supervisor] unusable_window_s", "hold_timeout_s (0.5 s)"],
    ),
    # --- 2. upper bounds, absurd values, non-finite numbers
    ("hold_timeout_huge", R, recipe(supervisor={"hold_timeout_s": 1e9}), ["[supervisor] hold_timeout_s", "<= 5 s"]),
    ("frozen_huge", R, recipe(supervisor={"frozen_s": 1e9}), ["[supervisor] frozen_s", "<= 10 s"]),
    ("rpm_rate_huge", R, recipe(limits={"rpm_rate": 1e12}), ["[limits] rpm_rate", "<= 20000 rpm/s"]),
    ("z_rate_huge", R, recipe(limits={"z_rate": 1e6}), ["[limits] z_rate", "<= 50 mm/s"]),
    ("rpm_max_huge", R, recipe(limits={"rpm_max": 1e308}), ["[limits] rpm_max", "<= 30000 rpm"]),
    ("z_min_far", R, recipe(limits={"z_min_mm": -1e9}), ["[limits] z_min_mm", ">= -1000"]),
    ("z_max_far", R, recipe(limits={"z_max_mm": 1e9}), ["[limits] z_max_mm", "<= 1000"]),
    (
        "rpm_max_integer_beyond_float",
        R,
        recipe_text_with("rpm_max = 2900.0", "rpm_max = 1" + "0" * 400),
        ["[limits] rpm_max", "far out of range"],
    ),
    ("seed_negative", R, recipe(cell={"seed": -1}), ["[cell] seed", ">= 0"]),
    ("duration_huge", R, recipe(weld={"duration_s": 1e9}), ["[weld] duration_s", "<= 3600 s"]),
    ("control_rate_huge", R, recipe(cell={"control_rate_hz": 1e9}), ["[cell] control_rate_hz", "<= 1000 Hz"]),
    ("plant_rate_huge", R, recipe(cell={"plant_rate_hz": 1e9}), ["[cell] plant_rate_hz", "<= 2000 Hz"]),
    ("tc_rate_huge", R, recipe(cell={"tc_rate_hz": 1e9}), ["[cell] tc_rate_hz", "<= 2000 Hz"]),
    ("force_rate_huge", R, recipe(cell={"force_rate_hz": 1e9}), ["[cell] force_rate_hz", "<= 10000 Hz"]),
    ("link_latency_huge", R, recipe(cell={"link_latency_s": 1e9}), ["[cell] link_latency_s", "<= 1 s"]),
    ("mpc_horizon_huge", R, recipe(controller={"mpc": {"horizon_s": 1e9}}), ["[controller.mpc] horizon_s", "<= 10 s"]),
    (
        "mpc_horizon_periods",
        R,
        recipe(
            cell={"control_rate_hz": 100.0}, supervisor={"step_budget_s": 0.005}, controller={"mpc": {"horizon_s": 3.0}}
        ),
        ["[controller.mpc] horizon_s", "300 control periods", "at most 200"],
    ),
    ("mpc_max_iter_huge", R, recipe(controller={"mpc": {"max_iter": 10**12}}), ["[controller.mpc] max_iter"]),
    ("nan_in_model", R, recipe_text_with("Kp_T = 0.04 ", "Kp_T = nan "), ["[model] Kp_T", "not a finite number"]),
    (
        "inf_in_schedule",
        R,
        recipe_text_with("[20.0, 560.0]", "[20.0, inf]"),
        ["[weld] T_ref_degC[1][1]", "not a finite number"],
    ),
    ("inf_in_supervisor", R, recipe_text_with("frozen_s = 0.5", "frozen_s = -inf"), ["[supervisor] frozen_s"]),
    ("nan_in_controller", R, recipe_text_with("Kc_T = 20.0", "Kc_T = nan"), ["[controller.integral] Kc_T"]),
    (
        "key_with_newline",
        R,
        recipe_text_with("[model]", '[model]\n"col\\nour" = 1'),
        ["[model] 'col\\nour'", "unknown key"],
    ),
    (
        "long_string_value",
        R,
        recipe_text_with("Kp_T = 0.04 ", f'Kp_T = "{"x" * 100000}" '),
        ["[model] Kp_T", "expected a number", "..."],
    ),
    # --- 4. recipe and program files that are no text, too big, missing, a directory
    ("recipe_random_bytes", R, raw("noise.toml", RANDOM), ["noise.toml: file: not a text file (UTF-8 TOML expected)"]),
    (
        "recipe_noise",
        R,
        raw("noise2.toml", NOISE),
        ["noise2.toml: file: not a text file (UTF-8 TOML expected)", "is not UTF-8"],
    ),
    (
        "recipe_latin1",
        R,
        raw("latin1.toml", recipe_text().replace("# fswmpc", "# caf\u00e9", 1).encode("latin-1")),
        ["latin1.toml: file: not a text file (UTF-8 TOML expected): byte 0xe9 at offset"],
    ),
    ("recipe_png", R, raw("picture.toml", PNG), ["picture.toml: file: not a text file (UTF-8 TOML expected)"]),
    ("recipe_utf16", R, raw("wide.toml", recipe_text().encode("utf-16")), ["wide.toml: file: not a text file"]),
    ("recipe_oversized", R, oversized("huge.toml", MAX_TOML_BYTES + 1), ["huge.toml: file: larger than 64 MiB"]),
    ("recipe_directory", R, directory("dir.toml"), ["dir.toml: file: is a directory"]),
    ("recipe_missing", R, missing("nope.toml"), ["nope.toml: file: not found"]),
    ("recipe_syntax", R, text("syntax.toml", "[model\nKp_T = 1\n"), ["syntax.toml: TOML syntax"]),
    (
        "recipe_nested_too_deep",
        R,
        text("deep.toml", "a = " + "[" * 5000 + "]" * 5000 + "\n"),
        ["deep.toml: TOML syntax", "nested too deeply"],
    ),
    ("analyze_recipe_png", ["analyze", "--recipe", "FILE"], raw("picture.toml", PNG), ["picture.toml", "not a text"]),
    ("program_png", ["simulate", "--program", "FILE"], raw("prog.toml", PNG), ["prog.toml: file: not a text file"]),
    ("program_directory", ["simulate", "--program", "FILE"], directory("prog.toml"), ["prog.toml: file: is a dir"]),
    (
        "program_duration_huge",
        ["simulate", "--program", "FILE"],
        program(duration_s=1e9),
        ["[program] duration_s", "<= 3600 s"],
    ),
    (
        "program_nan",
        ["simulate", "--program", "FILE"],
        text("p.toml", "[program]\nduration_s = nan\nrpm = [[0.0, 2000.0]]\nz_mm = [[0.0, 10.5]]\n"),
        ["p.toml: [program] duration_s", "not a finite number"],
    ),
    # --- 4. logs (CSV)
    ("log_random_bytes", LOG, raw("noise.csv", RANDOM), ["noise.csv: file: not a text file (UTF-8 CSV expected)"]),
    ("log_noise", LOG, raw("noise2.csv", NOISE), ["noise2.csv: file: not a text file (UTF-8 CSV expected)"]),
    (
        "log_latin1",
        LOG,
        raw("l1.csv", ("# d\u00e9j\u00e0\n" + LOG_HEADER + _log_rows()).encode("latin-1")),
        ["l1.csv: file: not a text file (UTF-8 CSV expected): byte 0xe9 at offset 3"],
    ),
    ("log_png", LOG, raw("picture.csv", PNG), ["picture.csv: file: not a text file (UTF-8 CSV expected)"]),
    (
        "log_field_too_long",
        LOG,
        text("long.csv", LOG_HEADER + _log_rows(3) + '"' + "x" * 200_000 + '",1,2,3,4\n'),
        ["long.csv: line 5", "CSV field limit"],
    ),
    ("log_oversized", LOG, oversized("huge.csv", 64 * 2**20 + 1), ["huge.csv: file: larger than 64 MiB"]),
    ("log_directory", LOG, directory("dir.csv"), ["dir.csv: file: is a directory"]),
    ("log_missing", LOG, missing("nope.csv"), ["nope.csv: file: not found"]),
    (
        "log_nan_time",
        LOG,
        text("nan.csv", LOG_HEADER + _log_rows(5) + "nan,2000,10.5,550,4000\n" + _log_rows(6)),
        ["nan.csv: line 7, column t_s", "not a finite number"],
    ),
    # --- 5. cell file
    (
        "cell_ack_at_link_timeout",
        CELL,
        cell(robot={"ack_timeout_s": 1.0}),
        ["bad_cell.toml: [robot] ack_timeout_s", "shorter than link_timeout_s", "allowed"],
    ),
    (
        "cell_registers_overlap",
        CELL,
        cell(spindle={"registers": {"torque": {"address": 0}}}),
        ["[spindle.registers.torque] address", "overlaps [spindle.registers.speed]"],
    ),
    (
        "cell_32bit_overlap",
        CELL,
        cell(spindle={"registers": {"speed": {"type": "int32"}}}),
        ["[spindle.registers.torque] address", "32-bit types take two registers"],
    ),
    (
        "cell_status_bits_shared",
        CELL,
        cell(spindle={"status_bits": {"tripped": 0}}),
        ["[spindle.status_bits] tripped", "already the 'ready' bit"],
    ),
    (
        "cell_status_bit_outside_word",
        CELL,
        cell(spindle={"status_bits": {"tripped": 16}}),
        ["[spindle.status_bits] tripped", "16-bit status register"],
    ),
    (
        "cell_status_register_missing",
        CELL,
        cell(spindle={"registers": {"status": None}}),
        ["[spindle.registers.status]", "missing required register"],
    ),
    (
        "cell_speed_register_missing",
        CELL,
        cell(spindle={"registers": {"speed": None}}),
        ["[spindle.registers.speed]", "missing required register"],
    ),
    (
        "cell_register_address_missing",
        CELL,
        cell(spindle={"registers": {"trip_code": {"address": None}}}),
        ["[spindle.registers.trip_code] address", "missing required key"],
    ),
    ("cell_modbus_timeout_long", CELL, cell(spindle={"timeout_s": 10.0}), ["[spindle] timeout_s", "<= 5 s"]),
    (
        "cell_ack_timeout_long",
        CELL,
        cell(robot={"ack_timeout_s": 5.0, "link_timeout_s": 8.0}),
        ["[robot] ack_timeout_s", "<= 2 s"],
    ),
    ("cell_buffer_huge", CELL, cell(force={"buffer_s": 1e6}), ["[force] buffer_s", "<= 60 s"]),
    ("cell_rate_huge", CELL, cell(thermocouples={"rate_hz": 1e12}), ["[thermocouples] rate_hz", "<= 20000 Hz"]),
    ("cell_png", CELL, raw("cell.toml", PNG), ["cell.toml: file: not a text file (UTF-8 TOML expected)"]),
    ("cell_directory", CELL, directory("cell.toml"), ["cell.toml: file: is a directory"]),
    ("cell_nan", CELL, text("c.toml", "[robot]\nack_timeout_s = nan\n"), ["c.toml: [robot] ack_timeout_s", "finite"]),
    # --- 3. durations, seeds and other arguments
    ("duration_nan", [*SIM, "--duration", "nan"], None, ["--duration nan", "not a finite number", "allowed"]),
    ("duration_inf", [*SIM, "--duration", "inf"], None, ["--duration inf", "not a finite number"]),
    ("duration_arg_huge", [*SIM, "--duration", "1e9"], None, ["--duration 1e+09", "allowed: 0 < s <= 3600"]),
    ("duration_negative", [*SIM, "--duration", "-1"], None, ["--duration -1", "out of range"]),
    ("duration_zero", [*SIM, "--duration", "0"], None, ["--duration 0", "out of range"]),
    ("duration_text", [*SIM, "--duration", "long"], None, ["--duration long", "not a number of seconds"]),
    ("duration_below_settling", [*SIM, "--duration", "2"], None, ["--duration 2", "settling window"]),
    ("seed_negative_arg", [*SIM, "--seed", "-1"], None, ["--seed -1", ">= 0"]),
    ("compare_duration_inf", ["compare", "--scenario", "fig21", "--duration", "inf"], None, ["--duration inf"]),
    ("compare_duration_huge", ["compare", "--scenario", "all", "--duration", "1e9"], None, ["--duration 1e+09"]),
    ("compare_seed_negative", ["compare", "--scenario", "fig21", "--seed", "-5"], None, ["--seed -5"]),
    ("program_duration_arg", ["simulate", "--program", "FILE", "--duration", "nan"], program(), ["--duration nan"]),
    (
        "segment_inf",
        ["identify", "FILE", "--segment", "1:inf"],
        text("x.csv", LOG_HEADER + _log_rows()),
        ["--segment '1:inf'", "finite"],
    ),
    (
        "segment_nan",
        ["identify", "FILE", "--segment", "nan:2"],
        text("x.csv", LOG_HEADER + _log_rows()),
        ["--segment 'nan:2'"],
    ),
    ("map_count_huge", ["map", "--delays", "0:0.3:1000000000"], None, ["--delays '0:0.3:1000000000'", "count"]),
    ("map_grid_too_big", ["map", "--delays", "0:0.3:100", "--fn", "0.5:5:100"], None, ["grid points", "2500"]),
    ("map_stop_nan", ["map", "--fn", "0.5:nan:3"], None, ["--fn '0.5:nan:3'", "finite"]),
    ("map_stop_huge", ["map", "--delays", "0:1e9:3"], None, ["--delays '0:1e9:3'", "stop <= 5 s"]),
    ("plan_steps_count_huge", ["plan-steps", "--rpm-steps", "1000000000"], None, ["--rpm-steps 1000000000"]),
    ("plan_steps_step_nan", ["plan-steps", "--z-step", "nan"], None, ["--z-step nan", "finite"]),
    ("plot_unknown_type", [*SIM, "--plot", "OUT/figure.xyz"], None, ["--plot", "unknown file type '.xyz'"]),
    ("plot_missing_directory", [*SIM, "--plot", "OUT/no/such/figure.png"], None, ["--plot", "does not exist"]),
    ("log_into_directory", [*SIM, "--log", "OUT"], None, ["--log", "is a directory"]),
    ("plan_steps_out_missing_dir", ["plan-steps", "--out", "OUT/no/program.toml"], None, ["--out", "does not exist"]),
]


def _argv(case_argv: list[str], tmp: Path, built: Path | None) -> list[str]:
    out = []
    for a in case_argv:
        if a == "FILE":
            out.append(str(built))
        elif a.startswith("OUT"):
            out.append(str(tmp) + a[3:])
        else:
            out.append(a)
    return out


@pytest.mark.parametrize(("argv", "make", "words"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, argv, make, words):
    built = make(tmp_path) if make else None
    code, _, err = run(capsys, _argv(argv, tmp_path, built))
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert code == 2, err
    assert lines[0].startswith("fswmpc: error: "), err
    for w in words:
        assert w in lines[0], lines[0]


def test_case_ids_are_unique():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))


def test_unreadable_file_is_one_line(capsys, tmp_path, monkeypatch):
    path = tmp_path / "secret.toml"
    path.write_text(recipe_text())
    if os.name == "posix" and os.geteuid() != 0:
        path.chmod(0)
    else:  # root reads any file: make it unreadable for this test only
        real_open = Path.open

        def open_(self, *args, **kwargs):
            if self.name == "secret.toml":
                raise PermissionError(13, "Permission denied", str(self))
            return real_open(self, *args, **kwargs)

        monkeypatch.setattr(Path, "open", open_)
        real_os_open = os.open  # the log readers open files with os.open (fswmpc.logformat.read_file_bytes)

        def os_open(name, *args, **kwargs):
            if Path(name).name == "secret.toml":
                raise PermissionError(13, "Permission denied", str(name))
            return real_os_open(name, *args, **kwargs)

        monkeypatch.setattr(os, "open", os_open)
    try:
        for argv in (["recipe", "check", str(path)], ["identify", str(path)]):
            code, _, err = run(capsys, argv)
            assert code == 2 and len(err.splitlines()) == 1, err
            assert "secret.toml: file: cannot be read: permission denied" in err, err
    finally:
        path.chmod(0o600)


def test_recipe_with_a_byte_order_mark_is_read(capsys, tmp_path):
    """Editors on Windows write a BOM: that is still a UTF-8 text file."""
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + recipe_text().encode())
    code, out, err = run(capsys, ["recipe", "check", str(path)])
    assert code == 0 and "ok" in out, err


def test_good_inputs_still_pass(capsys, tmp_path):
    """The shipped recipe and cell file, a log at the new limits, and durations at the bound are accepted."""
    assert run(capsys, ["recipe", "check", str(default_recipe_path())])[0] == 0
    log = tmp_path / "ok.csv"
    log.write_text(LOG_HEADER + _log_rows())
    from fswmpc.drivers.config import load_cell_config
    from fswmpc.logformat import read_log

    assert len(read_log(log)) == 12
    assert load_cell_config().spindle.timeout_s <= 5
    assert check_duration("3600") == 3600.0 and check_duration(0.5) == 0.5
    assert check_seed(0) == 0 and check_seed(None) is None


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ("nan", "not a finite number"),
        (float("inf"), "not a finite number"),
        ("-inf", "not a finite number"),
        (1e9, "out of range"),
        (-1.0, "out of range"),
        (0, "out of range"),
        ("ten", "not a number"),
        ("", "not a number"),
        (None, "not a number"),
    ],
)
def test_check_duration(value, words):
    with pytest.raises(CLIError) as exc:
        check_duration(value, "--traverse", max_s=600.0)
    msg = str(exc.value)
    assert msg.startswith("--traverse ") and words in msg and "allowed: 0 < s <= 600" in msg
    assert "\n" not in msg
