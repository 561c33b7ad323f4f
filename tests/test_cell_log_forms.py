"""Reading a cell's logs: the three accepted forms (the shipped examples) and bad logs, named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cell_logs import PARAMETER_SETS, simulate_cell, write_uniform

from fswmpc.identification import IdentificationError, identify, load_log, read_cell_log
from fswmpc.identification.conditioning import condition
from fswmpc.logformat import LogFormatError
from fswmpc.recipe import load_recipe

EXAMPLES = Path(__file__).parent / "data" / "logs"
STREAMS = "+".join(str(EXAMPLES / f"streams_{p}.csv") for p in ("commands", "thermocouples", "dynamometer"))


def test_the_three_example_forms_give_the_same_rows():
    """500 Hz rows, 333/2500 Hz streams with empty cells, one file per stream: same averages."""
    logs = [
        load_log(EXAMPLES / "uniform_500hz.csv"),
        load_log(EXAMPLES / "multirate_empty_cells.csv"),
        load_log(STREAMS),
    ]
    for c in logs:
        assert set(c.averaged) == {"T_probe_degC", "T_shoulder_degC", "F_N"}
        assert c.log.period_s == pytest.approx(0.02)
        assert np.std(np.diff(c.log.F_N)) < 60.0  # the +-750 N ripple is averaged out
    t = np.intersect1d(*(np.round(c.log.t_s, 6) for c in logs[:2]))
    rows = [{k: np.interp(t, c.log.t_s, getattr(c.log, k)) for k in ("F_N", "T_probe_degC", "z_cmd_mm")} for c in logs]
    for other in rows[1:]:
        # the 500 Hz file shows the command change up to 2 ms late: one row's mean differs
        assert np.mean(np.abs(other["z_cmd_mm"] - rows[0]["z_cmd_mm"])) < 0.01
        assert np.sqrt(np.mean((other["F_N"] - rows[0]["F_N"]) ** 2)) < 20.0  # noise of the averages
        assert np.sqrt(np.mean((other["T_probe_degC"] - rows[0]["T_probe_degC"]) ** 2)) < 0.5
    torque = read_cell_log(EXAMPLES / "multirate_empty_cells.csv").stream("torque_Nm")
    assert torque is not None and torque.rate_hz == pytest.approx(5.0) and len(torque) == 4
    assert logs[1].rates_hz["torque_Nm"] == pytest.approx(5.0)
    # the z* step of the example shows in the averaged force (about K_F * 0.6 mm, delayed)
    F = logs[0].log.F_N
    assert F[-5:].mean() - F[:5].mean() > 150.0


def test_fswmpc_logs_are_used_row_by_row(tmp_path):
    path = tmp_path / "own.csv"
    t = np.arange(40) * 0.05
    rows = [f"{x:.2f},2000,10.5,{550 + np.sin(x):.4f},{4000 + 10 * np.cos(x):.3f}" for x in t]
    path.write_text("t_s,rpm_cmd,z_cmd_mm,T_probe_degC,F_N\n" + "\n".join(rows) + "\n")
    c = load_log(path)
    assert c.averaged == () and len(c.log) == 40 and c.log.period_s == pytest.approx(0.05)


def _csv(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


HEADER = "t_s,rpm_cmd,z_cmd_mm,T_probe_degC,F_N"


def _rows(n: int = 50) -> list[str]:
    return [f"{0.002 * k:.3f},2000,10.5,{550 + 0.1 * np.sin(k):.3f},{4000 + np.cos(k):.2f}" for k in range(n)]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda r: r.__setitem__(7, r[6]), r"line 9, column t_s: 0\.012 repeats 0\.012 s of line 8"),
        (lambda r: r.__setitem__(7, "0.001" + r[7][5:]), r"line 9, column t_s: 0\.001 goes back from 0\.012"),
        (lambda r: r.__setitem__(5, "0.010,2000,10.5,550,nan"), r"line 7, column F_N: 'nan' is not a finite"),
        (lambda r: r.__setitem__(5, "0.010,2000,10.5,inf,4000"), r"line 7, column T_probe_degC: 'inf' is not a finite"),
    ],
)
def test_bad_rows_name_file_line_and_column(tmp_path, edit, message):
    rows = _rows()
    edit(rows)
    path = _csv(tmp_path / "bad.csv", HEADER, rows)
    with pytest.raises(LogFormatError, match=message) as err:
        read_cell_log(path)
    assert str(path) in str(err.value)


def test_skipped_rows_are_counted(tmp_path):
    rows = _rows(200)
    rows.insert(10, "0.0191,,,,")  # a time without any sample
    path = _csv(tmp_path / "skip.csv", HEADER, rows)
    cell = read_cell_log(path)
    assert cell.skipped["no_sample"] == 1 and cell.rows == 201
    assert condition(cell).skipped["no_sample"] == 1


def test_a_gap_in_a_stream_names_its_lines(tmp_path):
    rows = _rows(400)
    for k in range(100, 300):  # the dynamometer drops out for 0.4 s
        rows[k] = rows[k].rsplit(",", 1)[0] + ","
    with pytest.raises(LogFormatError, match=r"column F_N, lines 101-302: no sample from t = 0\.198 to 0\.6"):
        load_log(_csv(tmp_path / "gap.csv", HEADER, rows))


@pytest.fixture(scope="module")
def raw_log(tmp_path_factory):
    sig = simulate_cell(PARAMETER_SETS["mid"], seed=4, n_rpm=4, n_z=4)
    return sig, write_uniform(sig, tmp_path_factory.mktemp("raw") / "raw.csv", rate_hz=250.0, seed=4)


def _edited(raw_log, tmp_path, column: str, change) -> Path:
    import csv

    _, path = raw_log
    rows = list(csv.reader(path.open()))
    i = rows[0].index(column)
    for k, row in enumerate(rows[1:], start=1):
        row[i] = change(k, float(row[i]))
    out = tmp_path / "edited.csv"
    with out.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return out


def test_units_that_look_wrong_are_named(raw_log, tmp_path):
    base = load_recipe()
    kn = _edited(raw_log, tmp_path, "F_N", lambda k, v: f"{v / 1000:.6f}")
    with pytest.raises(IdentificationError, match=r"column F_N: median [34]\.\d+, .* looks like kN; log it in newtons"):
        identify([load_log(kn)], base)
    kelvin = _edited(raw_log, tmp_path, "T_probe_degC", lambda k, v: f"{v + 273.15:.4f}")
    with pytest.raises(IdentificationError, match=r"column T_probe_degC: median 8\d\d.*looks like kelvin"):
        identify([load_log(kelvin)], base)


def test_stuck_sensor_names_its_lines(raw_log, tmp_path):
    stuck = _edited(raw_log, tmp_path, "F_N", lambda k, v: "6000" if 1000 <= k < 2000 else f"{v:.3f}")
    with pytest.raises(
        IdentificationError, match=r"F_N in .*edited\.csv holds 6000 exactly from .* \(lines 1001-2000\)"
    ):
        identify([load_log(stuck)], load_recipe(), timing="none")


def test_too_few_samples_in_a_step(raw_log, tmp_path):
    """A thermocouple logged at 2 Hz cannot show a 0.3 s delay: named, with the count."""
    slow = _edited(raw_log, tmp_path, "T_probe_degC", lambda k, v: f"{v:.4f}" if k % 125 == 1 else "")
    with pytest.raises(
        IdentificationError, match=r"too few T_probe_degC samples in the rpm_cmd steps \(at most [0-9] in"
    ):
        identify([load_log(slow)], load_recipe(), timing="none")
