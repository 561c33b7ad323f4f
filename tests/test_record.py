"""One record of a run: the loop's rows, the log and the Trace share the columns of fswmpc.record,
and a run's metrics are the same computed from memory and from its log read back."""

from __future__ import annotations

import math

import numpy as np
import pytest

import fswmpc
from fswmpc.logformat import read_log_rows
from fswmpc.metrics import compute_metrics
from fswmpc.record import COLUMNS, LOG_COLUMNS, MEMORY_ONLY, NUMBER_COLUMNS, PUBLIC_COLUMNS, SIGNALS, by_name
from fswmpc.runtime.log import WeldLogWriter
from fswmpc.trace import Trace

RECIPE = fswmpc.load_recipe("paper")
#: The log writes floats to 10 significant digits (commands and times to fixed decimals): the
#: metrics read back from it agree to that, counts and what is undefined exactly.
RTOL = 1e-6


def _short(name: str):
    sc = fswmpc.get_scenario(name, RECIPE)
    return sc.with_duration(max(8.0, sc.settle_s + 5.0))


def test_the_registry_is_one_list_of_named_described_columns():
    names = [c.name for c in COLUMNS]
    assert len(names) == len(set(names)) and tuple(names) == LOG_COLUMNS
    assert PUBLIC_COLUMNS == ("t_s", "rpm_cmd", "z_cmd_mm", "T_probe_degC", "T_shoulder_degC", "F_N")
    assert set(SIGNALS) <= set(NUMBER_COLUMNS) and not set(MEMORY_ONLY) & set(names)
    for c in COLUMNS:
        assert c.meaning and c.where in ("both", "sim", "cell") and c.kind in ("number", "flag", "text")
        assert c.kind == "number" or c.unit == "", c.name
    assert by_name("T_true_degC").where == "sim" and by_name("torque_Nm").where == "cell"
    assert by_name("z_cmd_mm").unit == "mm" and by_name("rpm_cmd").unit == "rpm" and by_name("t_s").unit == "s"


def test_the_writer_refuses_a_key_that_is_no_column(tmp_path):
    with WeldLogWriter(tmp_path / "w.csv") as log:
        log.write({"t_s": 0.0, "rpm_cmd": 2000.0, "terms": {"i": 1.0}})  # memory-only keys are not logged
        with pytest.raises(ValueError, match="no_such_column"):
            log.write({"t_s": 0.05, "no_such_column": 1.0})
    rows, _ = read_log_rows(tmp_path / "w.csv")
    assert len(rows) == 1 and list(rows[0]) == list(LOG_COLUMNS)


def _same(a, b) -> bool:
    if a is None or b is None or isinstance(a, int) or isinstance(b, int):
        return a == b
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == pytest.approx(b, rel=RTOL, abs=1e-9)


@pytest.mark.parametrize("name", fswmpc.scenario_names(RECIPE))
def test_metrics_from_memory_equal_those_from_the_log_read_back(name, tmp_path):
    sc = _short(name)
    path = tmp_path / f"{name}.csv"
    run = fswmpc.simulate(RECIPE, sc, "integral", log=path)
    back = Trace.from_log(path, sc, RECIPE, "integral")
    assert list(run.trace) == list(back) == list(NUMBER_COLUMNS)  # the same columns both ways
    assert run.trace.n == back.n > 100
    mem, log = run.metrics.as_dict(), compute_metrics(back).as_dict()
    assert mem.keys() == log.keys()
    differ = {k: (mem[k], log[k]) for k in mem if not _same(mem[k], log[k])}
    assert not differ, f"{name}: memory vs log {differ}"
    # what only the simulated process knows is in the log too
    assert mem["max_abs_err_F_process"] is not None or mem["max_abs_err_T_process"] is not None
    for col in ("T_true_degC", "F_true_N", "rpm_ctrl", "z_ctrl_mm"):
        np.testing.assert_allclose(back[col], run.trace[col], rtol=RTOL, equal_nan=True)
