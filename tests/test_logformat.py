"""The weld log reader: public columns, any order, extras ignored, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from fswmpc.logformat import REQUIRED_COLUMNS, LogFormatError, WeldLog, read_log, write_log


def _log(n: int = 40) -> WeldLog:
    t = np.arange(n) * 0.05
    return WeldLog("x", t, 2000 + 0 * t, 10.5 + 0 * t, 550 + np.sin(t), 4000 + 10 * np.cos(t), 525 + np.sin(t))


def _write(path, header: list[str], rows: list[list[str]]) -> None:
    path.write_text("\n".join([",".join(header), *[",".join(r) for r in rows]]) + "\n")


def test_round_trip_and_columns(tmp_path):
    path = tmp_path / "a.csv"
    write_log(_log(), path)
    log = read_log(path)
    assert len(log) == 40 and log.period_s == pytest.approx(0.05)
    np.testing.assert_allclose(log.T_probe_degC, _log().T_probe_degC, rtol=1e-6)
    np.testing.assert_allclose(log.temperature("shoulder"), _log().T_shoulder_degC, rtol=1e-6)


def test_any_order_extra_columns_comments_and_no_shoulder(tmp_path):
    path = tmp_path / "b.csv"
    header = ["F_N", "status", "t_s", "z_cmd_mm", "T_probe_degC", "rpm_cmd"]
    rows = [[str(4000 + k), "ok", f"{0.05 * k:.2f}", "10.5", str(550 + k), "2000"] for k in range(12)]
    path.write_text("# a comment line\n" + ",".join(header) + "\n" + "\n".join(",".join(r) for r in rows))
    log = read_log(path)
    assert log.T_shoulder_degC is None
    assert log.F_N[3] == 4003 and log.T_probe_degC[3] == 553 and log.rpm_cmd[0] == 2000
    with pytest.raises(LogFormatError, match="T_shoulder_degC"):
        log.temperature("shoulder")


def test_missing_column_names_file_and_column(tmp_path):
    path = tmp_path / "c.csv"
    header = [c for c in REQUIRED_COLUMNS if c != "F_N"]
    _write(path, header, [["0"] * len(header)] * 12)
    with pytest.raises(LogFormatError) as err:
        read_log(path)
    assert str(path) in str(err.value) and "missing column F_N" in str(err.value)


def test_bad_value_names_line_and_column(tmp_path):
    path = tmp_path / "d.csv"
    rows = [[f"{0.05 * k:.2f}", "2000", "10.5", "550", "4000"] for k in range(12)]
    rows[4][4] = "oops"
    _write(path, list(REQUIRED_COLUMNS), rows)
    with pytest.raises(LogFormatError, match=r"line 6, column F_N: 'oops' is not a finite number"):
        read_log(path)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ((5, 0, "0.1"), "does not increase"),
        ((6, 0, "0.9"), "without gaps"),
        ((2, 1, ""), "line 4, column rpm_cmd"),
    ],
)
def test_time_and_blank_errors(tmp_path, change, message):
    path = tmp_path / "e.csv"
    rows = [[f"{0.05 * k:.2f}", "2000", "10.5", "550", "4000"] for k in range(12)]
    k, c, text = change
    rows[k][c] = text
    if message == "without gaps":
        for j in range(k, 12):
            rows[j][0] = f"{0.05 * j + 0.5:.2f}"
    _write(path, list(REQUIRED_COLUMNS), rows)
    with pytest.raises(LogFormatError, match=message):
        read_log(path)


def test_missing_file_and_short_log(tmp_path):
    with pytest.raises(LogFormatError, match="not found"):
        read_log(tmp_path / "none.csv")
    path = tmp_path / "f.csv"
    _write(path, list(REQUIRED_COLUMNS), [["0", "1", "1", "1", "1"]])
    with pytest.raises(LogFormatError, match="at least"):
        read_log(path)


def test_weld_rows_read_as_every_log_comments_names_and_csv_errors(tmp_path):
    """A live weld's rows (report, replay, Trace.from_log) go through the one reader of every log."""
    from fswmpc.logformat import read_log_rows

    p = tmp_path / "weld.csv"
    p.write_text("# fswmpc weld log\n t_s , rpm_cmd,action\n0.05,1700,control\n# a note\n0.10,1710\n")
    rows, cut = read_log_rows(p)
    assert not cut
    assert rows == [
        {"t_s": "0.05", "rpm_cmd": "1700", "action": "control"},
        {"t_s": "0.10", "rpm_cmd": "1710", "action": None},  # a short row's missing cell
    ]
    p.write_text("t_s,rpm_cmd\n0.05,1700\n0.10," + "9" * 200_000 + "\n")
    with pytest.raises(LogFormatError) as e:
        read_log_rows(p)
    assert str(p) in str(e.value) and "line 3" in str(e.value)
