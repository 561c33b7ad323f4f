"""The public API: the names of ``import fswmpc``, the version, the model in python-control, and
the worked example of docs/api.md run as written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fswmpc
from fswmpc.cli import main
from fswmpc.process import frequency_response

ROOT = Path(__file__).resolve().parents[1]


def test_every_public_name_resolves_and_all_lists_them():
    for name in fswmpc.__all__:
        assert getattr(fswmpc, name) is not None, name
    assert {"load_recipe", "simulate", "compare", "Trace", "MPCController", "IntegralController"} <= set(fswmpc.__all__)
    assert set(fswmpc.__all__) == {"__version__", *fswmpc._PUBLIC} and set(fswmpc.__all__) <= set(dir(fswmpc))
    with pytest.raises(AttributeError):
        fswmpc.no_such_name  # noqa: B018


def test_import_is_light():
    """``import fswmpc`` loads neither the controllers (CasADi) nor python-control."""
    heavy = "('casadi', 'control', 'fswmpc.controllers')"
    code = f"import sys, fswmpc; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert out.strip() == "[]"


def test_version_in_python_and_on_the_command_line(capsys):
    assert re.match(r"\d+\.\d+", fswmpc.__version__) or fswmpc.__version__ == "0+unknown"
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"fswmpc {fswmpc.__version__}"


def test_the_model_in_python_control_is_the_model():
    """The delay-free state space and transfer function answer as the exact model with its delays
    set to zero; the exact-delay response is the one the analysis computes margins on."""
    model = fswmpc.load_recipe("paper").model
    w = np.array([0.05, 0.5, 2.0, 4.4, 20.0])
    no_delay = frequency_response(model.replace(Td_T=1e-12, Td_F=1e-12), w)
    ss = model.to_statespace()
    assert ss.input_labels == ["rpm_cmd", "z_cmd_mm"] and ss.output_labels == ["T_degC", "F_N"]
    np.testing.assert_allclose(ss(1j * w).transpose(2, 0, 1), no_delay, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.to_tf()(1j * w).transpose(2, 0, 1), no_delay, rtol=1e-7, atol=1e-12)
    frd = model.frequency_response(w)
    np.testing.assert_allclose(frd.complex.transpose(2, 0, 1), frequency_response(model, w))
    # the delay is exact: with the paper's Kp_Z = 0, T / w* is the lag times exp(-j w Td_T)
    assert model.Kp_Z == 0
    np.testing.assert_allclose(frd.complex[0, 0] / no_delay[:, 0, 0], np.exp(-1j * w * model.Td_T), atol=1e-9)


def test_trace_to_pandas_has_the_units():
    run = fswmpc.simulate("paper", "fig20", "integral")
    frame = run.trace.to_pandas()
    assert frame.index.name == "t_s" and len(frame) == run.trace.n
    assert frame.attrs["units"]["F_N"] == "N" and frame.attrs["units"]["rpm_cmd"] == "rpm"
    assert frame.attrs["units"]["z_cmd_mm"] == "mm" and frame.attrs["units"]["step_ms"] == "ms"
    np.testing.assert_array_equal(frame["F_N"].to_numpy(), run.trace["F_N"])


def test_the_worked_example_of_docs_api_runs(tmp_path, monkeypatch, capsys):
    text = (ROOT / "docs" / "api.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "docs/api.md has one worked example"
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], "docs/api.md", "exec"), {"__name__": "__docs__"})
    out = capsys.readouterr().out
    assert "integral" in out and "mpc" in out and "clean weld: True" in out
    assert (tmp_path / "fig22_integral_mpc.png").stat().st_size > 0
