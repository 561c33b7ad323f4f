"""The command line: public JSON fields, one-line errors, files written."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from fswmpc.cli import main


def run_cli(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_analyze_json(capsys):
    code, out, _ = run_cli(capsys, "analyze", "--json")
    assert code == 0
    d = json.loads(out)
    for loop in ("temperature", "force"):
        assert set(d[loop]) >= {"gain_margin_db", "phase_margin_deg", "crossover_hz", "bandwidth_hz"}
    assert d["temperature"]["gain_margin_db"] == pytest.approx(13.1, abs=0.1)


def test_simulate_json_plot_log(capsys, tmp_path):
    png, log = tmp_path / "f.png", tmp_path / "f.csv"
    code, out, _ = run_cli(
        capsys,
        "simulate",
        "--scenario",
        "fig21",
        "--controller",
        "integral",
        "--json",
        "--plot",
        str(png),
        "--log",
        str(log),
    )
    assert code == 0
    d = json.loads(out)
    assert d["scenario"] == "fig21" and d["controller"] == "integral"
    for key in (
        "iae_T",
        "iae_F",
        "max_abs_err_T",
        "max_abs_err_F",
        "time_outside_T_s",
        "time_outside_F_s",
        "limit_hits",
        "limit_violations",
        "phase_lag_T_deg",
        "magnitude_ratio_T",
    ):
        assert key in d["metrics"]
    assert d["metrics"]["limit_violations"] == 0
    assert png.stat().st_size > 20_000
    with log.open() as fh:
        rows = list(csv.DictReader(fh))
    periods = [r for r in rows if r["action"] not in ("exit", "end")]  # the weld log's own format
    assert len(periods) == 800 and rows[-1]["action"] == "end"
    assert {"t_s", "rpm_cmd", "z_cmd_mm", "T_probe_degC", "T_shoulder_degC", "F_N"} <= set(rows[0])


def test_map_json_small_grid(capsys):
    code, out, _ = run_cli(capsys, "map", "--json", "--delays", "0.1:0.3:3", "--fn", "0.5:2:3")
    assert code == 0
    d = json.loads(out)
    assert len(d["crossover_hz"]) == 3 and len(d["crossover_hz"][0]) == 3


def test_recipe_show_prints_the_paper_recipe(capsys):
    code, out, _ = run_cli(capsys, "recipe", "show")
    assert code == 0 and "Kp_T = 0.04" in out and "[limits]" in out


def _cli_error(capsys, args) -> tuple[int, str]:
    """Exit code and stderr of ``fswmpc ARGS`` run in this process (argparse's own errors exit)."""
    try:
        code = main(list(args))
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["simulate", "--scenario", "fig99"], "unknown scenario 'fig99'"),
        (["simulate", "--scenario", "fig21", "--controller", "pid"], "unknown controller 'pid'"),
        (["simulate", "--scenario", "fig21", "--duration", "2"], "--duration"),
        (["analyze", "--recipe", "/nonexistent.toml"], "not found"),
        (["map", "--delays", "abc"], "start:stop:count"),
        (["simulate"], "required"),
    ],
)
def test_bad_arguments_one_line_error(capsys, args, text):
    code, err = _cli_error(capsys, args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], err
    assert "Traceback" not in err


def test_the_program_exits_2_with_one_line_on_a_bad_argument():
    """``python -m fswmpc`` itself: the exit code and the one line reach the shell (the entry point)."""
    proc = subprocess.run(
        [sys.executable, "-m", "fswmpc", "simulate", "--scenario", "fig99"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "unknown scenario 'fig99'" in proc.stderr, proc.stderr


def test_bad_recipe_value_reported(capsys, tmp_path):
    from fswmpc.recipe import recipe_text

    bad = tmp_path / "bad.toml"
    bad.write_text(recipe_text().replace("Td_T = 0.4", "Td_T = -0.4"))
    code, err = _cli_error(capsys, ["analyze", "--recipe", str(bad)])
    assert code == 2
    assert "[model] Td_T" in err and "bad.toml" in err
