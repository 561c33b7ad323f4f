"""What ``fswmpc learn`` learns from: logs of completed welds made with the recipe it is given, each once.

The newest log must have been welded with the very recipe (its table included), every earlier
one with the same recipe but for its [feedforward]; an aborted weld, a log cut short by kill -9,
a log of another recipe or part program, and a log given twice are refused with one line that
names the log, why, and what to give instead. The logs are real: simulated welds
(``fswmpc simulate --log``) and live welds in virtual time with their run manifests
(:mod:`tests.weld_logs`).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from fswmpc.cli import main
from fswmpc.recipe import default_recipe_path, load_recipe, recipe_text
from fswmpc.runtime.manifest import manifest_path
from fswmpc.scenarios import SCENARIOS
from tests.weld_logs import killed, virtual_weld


def test_learn_refuses_a_log_welded_with_another_table(capsys, tmp_path):
    paper = str(default_recipe_path())
    log1, log2, r2, r3 = (str(tmp_path / n) for n in ("w1.csv", "w2.csv", "r2.toml", "r3.toml"))
    fig29 = ["--scenario", "fig29", "--duration", "30"]
    assert main(["simulate", *fig29, "--log", log1]) == 0
    assert main(["learn", log1, "--recipe", paper, "--out", r2, "--scenario", "fig29"]) == 0
    capsys.readouterr()
    # the second weld uses the learned table (the MPC applies it as it is, the integral law ramps it)
    for controller in ("mpc", "integral"):
        log = f"{log2}.{controller}.csv"
        assert main(["simulate", *fig29, "--recipe", r2, "--controller", controller, "--log", log]) == 0
        capsys.readouterr()
        # learning from it with the recipe of the first weld would score the wrong table
        assert main(["learn", log, "--recipe", paper, "--out", r3, "--scenario", "fig29"]) == 2
        err = capsys.readouterr().err
        assert "made with another table" in err and log in err and "--recipe" in err
    # with the recipe it was welded with it learns, from this weld and the one before (another table)
    assert main(["learn", log1, f"{log2}.mpc.csv", "--recipe", r2, "--out", r3, "--scenario", "fig29"]) == 0
    assert "learned from 2 weld" in capsys.readouterr().out


# ----------------------------------------------------------------------------- what learn refuses


@pytest.fixture(scope="module")
def welds(tmp_path_factory) -> dict[str, Path]:
    """Weld logs with their run manifests, made in virtual time on fig29 (20 s): a completed weld,
    one aborted on a force reading frozen at 2 s, one killed at 12 s (kill -9: no exit or end
    row, the start manifest), and one welded with another recipe (the paper's with a 10 % higher
    [model] Kp_T, a file of its own)."""
    tmp = tmp_path_factory.mktemp("welds")
    paper = load_recipe()
    other_path = tmp / "other.toml"
    other_path.write_text(recipe_text().replace("Kp_T = 0.04 ", "Kp_T = 0.044", 1))
    other = load_recipe(other_path)
    assert other.model.Kp_T == 0.044
    fig29 = SCENARIOS["fig29"]
    logs = {name: tmp / f"{name}.csv" for name in ("completed", "aborted", "other_recipe")}
    assert virtual_weld(logs["completed"], paper, fig29, 20.0) == "completed"
    assert virtual_weld(logs["aborted"], paper, fig29, 20.0, freeze_force_at_s=2.0) == "aborted"
    assert virtual_weld(logs["other_recipe"], other, fig29, 20.0) == "completed"
    logs["killed"] = killed(logs["completed"], tmp / "killed.csv", at_s=12.0)
    logs["other_recipe_file"] = other_path
    return logs


def _learn(capsys, tmp_path, *logs, recipe=None, extra=()) -> tuple[int, str, str, Path]:
    out = tmp_path / f"learned-{len(list(tmp_path.iterdir()))}.toml"
    argv = ["learn", *map(str, logs), "--recipe", str(recipe or default_recipe_path()), "--out", str(out), *extra]
    code = main(argv)
    o, e = capsys.readouterr()
    return code, o, e, out


def _one_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fswmpc: error: ") and "Traceback" not in err, err
    return lines[0]


def test_learn_refuses_the_log_of_an_aborted_weld(capsys, tmp_path, welds):
    log = welds["aborted"]
    code, _, err, out = _learn(capsys, tmp_path, log)
    line = _one_line(err)
    assert code == 2 and not out.exists()
    assert str(log) in line and "the weld aborted (P06" in line and "frozen" in line
    assert "learning needs a completed weld" in line
    # nor among other logs: the series is refused, not the aborted weld left out silently
    code, _, err, out = _learn(capsys, tmp_path, log, welds["completed"])
    assert code == 2 and str(log) in _one_line(err) and not out.exists()
    code, o, err, _ = _learn(capsys, tmp_path, welds["completed"])  # the completed weld of the same part learns
    assert code == 0 and "learned from 1 weld" in o, err


def test_learn_refuses_a_log_cut_short_by_kill_9(capsys, tmp_path, welds):
    log = welds["killed"]
    code, _, err, out = _learn(capsys, tmp_path, log)
    line = _one_line(err)
    assert code == 2 and not out.exists()
    assert str(log) in line and "no end row: the weld was cut short" in line and "completed weld" in line


def test_learn_refuses_a_log_welded_with_another_recipe(capsys, tmp_path, welds):
    log = welds["other_recipe"]
    code, _, err, out = _learn(capsys, tmp_path, log)
    line = _one_line(err)
    assert code == 2 and not out.exists()
    assert str(log) in line and str(welds["other_recipe_file"]) in line and "[model] differs" in line
    assert "--recipe the recipe it was welded with" in line
    # as an earlier weld of a series too (only its [feedforward] may differ)
    code, _, err, _ = _learn(capsys, tmp_path, log, welds["completed"])
    assert code == 2 and str(log) in _one_line(err)
    # with the recipe it was welded with, it learns
    code, o, err, _ = _learn(capsys, tmp_path, log, recipe=welds["other_recipe_file"])
    assert code == 0 and "learned from 1 weld" in o, err


def test_learn_takes_each_log_once(capsys, tmp_path, welds):
    log = welds["completed"]
    code, _, err, out = _learn(capsys, tmp_path, *[log] * 50)
    line = _one_line(err)
    assert code == 2 and not out.exists()
    assert str(log) in line and "50 times in all" in line and "give each log once" in line
    link = tmp_path / "link.csv"  # the same file under another name
    link.symlink_to(log)
    code, _, err, _ = _learn(capsys, tmp_path, log, link)
    assert code == 2 and f"{link}: the same file as {log}" in _one_line(err)
    copy = tmp_path / "copy.csv"  # another file, the same content
    copy.write_bytes(log.read_bytes())
    shutil.copy(manifest_path(log), manifest_path(copy))
    code, _, err, _ = _learn(capsys, tmp_path, log, copy)
    assert code == 2 and f"{copy}: the same content as {log}" in _one_line(err)


def test_learn_refuses_a_log_of_another_part_program(capsys, tmp_path):
    """Without a manifest (a simulation's log) the set-points must be those of --scenario."""
    log = tmp_path / "fig25.csv"
    assert main(["simulate", "--scenario", "fig25", "--duration", "10", "--log", str(log)]) == 0
    capsys.readouterr()
    code, _, err, out = _learn(capsys, tmp_path, log, extra=["--scenario", "fig29"])
    line = _one_line(err)
    assert code == 2 and not out.exists()
    assert str(log) in line and "set-point" in line and "--scenario fig29" in line
    code, o, err, _ = _learn(capsys, tmp_path, log, extra=["--scenario", "fig25"])
    assert code == 0 and "learned from 1 weld" in o, err


def test_learn_refuses_a_weld_that_ends_within_its_settling_window(capsys, tmp_path, recipe):
    log = tmp_path / "short.csv"  # fswmpc weld welds it (with a note), fswmpc simulate refuses it
    assert virtual_weld(log, recipe, SCENARIOS["fig29"], 2.5) == "completed"
    code, _, err, out = _learn(capsys, tmp_path, log)
    assert code == 2 and not out.exists()
    assert "ends within its settling window (3 s)" in _one_line(err)


def test_periods_the_supervisor_held_add_no_error(tmp_path, recipe):
    """A completed weld with a held period: its unusable reading is no error of the part."""
    from fswmpc.learning.record import record_from_log

    src = tmp_path / "weld.csv"
    assert virtual_weld(src, recipe, SCENARIOS["fig29"], 8.0) == "completed"
    lines = src.read_text().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    col = {c: i for i, c in enumerate(header)}
    for k in range(100, 106):  # rows 100..105: held, their force reading off by 3000 N
        cells = lines[k].rstrip("\n").split(",")
        cells[col["action"]] = "hold"
        cells[col["F_N"]] = str(float(cells[col["F_N"]]) + 3000.0)
        lines[k] = ",".join(cells) + "\n"
    held = tmp_path / "held.csv"
    held.write_text("".join(lines))
    shutil.copy(manifest_path(src), manifest_path(held))
    plain, with_hold = record_from_log(src, recipe), record_from_log(held, recipe)
    assert np.all(with_hold.error[:, 99:105] == 0.0) and np.any(plain.error[:, 99:105] != 0.0)
    np.testing.assert_array_equal(with_hold.error[:, :99], plain.error[:, :99])
