"""System identification from step tests: round trips on the simulated cell, errors, CLI.

Logs are simulated with the planned step-test program (designed from the
paper's [model], the prior) on plants whose [plant] differs from Table 1,
with the cell's ripple and noise, and identified with the paper's recipe as
base. Each log is made once per module.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w

from fswmpc.analysis import analyze_paper_controller
from fswmpc.cli import main
from fswmpc.identification import (
    PARAM_NAMES,
    IdentificationError,
    cell_timing,
    fitted_recipe_table,
    identify,
    simulate_response,
)
from fswmpc.identification.steptest import plan_steps, program_scenario
from fswmpc.logformat import WeldLog
from fswmpc.loop import simulate
from fswmpc.recipe import load_recipe, recipe_from_dict

#: Plants that differ from Table 1 (the round-trip acceptance sets).
PLANTS = {
    "stiffer_robot": {"K_F": 1000.0, "fn_hz": 1.2, "zeta": 0.25, "tau_z": 0.05, "tau_T": 0.08},
    "longer_delays": {"Td_T": 0.55, "Td_F": 0.45, "Kp_Z": -0.004, "tau_T": 0.1},
    "thermal": {"Kp_T": 0.055, "tau_T": 0.15, "Kp_W": 0.3, "zeta": 0.35, "fn_hz": 0.9},
    "low_damping": {
        "zeta": 0.12,
        "fn_hz": 0.55,
        "K_F": 400.0,
        "tau_z": 0.1,
        "Kp_Z": 0.003,
        "tau_T": 0.08,
    },
}
RELATIVE = (
    "Kp_T",
    "tau_T",
    "Kp_W",
    "K_F",
    "tau_z",
    "zeta",
    "fn_hz",
)  # gains and time constants: 10 %
DELAYS = ("Td_T", "Td_F")  # 0.03 s
#: The default timing (robot tick and latency estimated from the log) on one plant, this
#: project's [cell] (the recipe's timing) on the others: both must recover the plant.
TIMING = {"thermal": "estimate"}


def _recipe_with_plant(plant: dict, **cell):
    base = load_recipe()
    raw = dict(base.raw)
    raw["plant"] = plant
    if cell:
        raw["cell"] = {**raw.get("cell", {}), **cell}
    return recipe_from_dict(raw, "<test plant>")


def _log_of(result) -> WeldLog:
    tr = result.trace
    return WeldLog(
        "sim",
        tr["t_s"],
        tr["rpm_cmd"],
        tr["z_cmd_mm"],
        tr["T_probe_degC"],
        tr["F_N"],
        tr["T_shoulder_degC"],
    )


@pytest.fixture(scope="module")
def base():
    return load_recipe()


@pytest.fixture(scope="module")
def program(base):
    return plan_steps(base).program


_fits: dict[str, tuple] = {}


def _fit(name: str, base, program):
    if name not in _fits:
        plant = _recipe_with_plant(PLANTS.get(name, {}))
        log = _log_of(simulate(plant, program_scenario(program, plant), seed=7))
        _fits[name] = (plant, identify([log], base, timing=TIMING.get(name, "recipe")))
    return _fits[name]


def test_model_reproduces_the_noise_free_cell(base, program):
    """The fit's model (robot hold, delays, revolution average, couplings) is the cell's."""
    plant = _recipe_with_plant(
        PLANTS["longer_delays"],
        T_ripple_probe_degC=0.0,
        T_ripple_shoulder_degC=0.0,
        F_ripple_N=0.0,
        T_noise_degC=0.0,
        F_noise_N=0.0,
    )
    log = _log_of(simulate(plant, program_scenario(program, plant)))
    w, z = log.rpm_cmd - log.rpm_cmd[0], log.z_cmd_mm - log.z_cmd_mm[0]
    T, F = simulate_response(
        plant.plant, w, z, cell_timing(log.period_s, 60.0 / np.median(log.rpm_cmd), plant), phase=0
    )
    eT = log.T_probe_degC - plant.operating_point.T_degC - T
    eF = log.F_N - plant.operating_point.F_N - F
    assert np.ptp(T) > 15 and np.ptp(F) > 500
    assert np.sqrt(np.mean(eT**2)) < 0.03 and np.max(np.abs(eT)) < 0.15  # degC, of 20 degC steps
    assert np.sqrt(np.mean(eF**2)) < 0.6 and np.max(np.abs(eF)) < 3.0  # N, of 600 N steps
    # the other robot phase is clearly worse: the phase is identifiable
    T1, _ = simulate_response(
        plant.plant, w, z, cell_timing(log.period_s, 60.0 / np.median(log.rpm_cmd), plant), phase=1
    )
    assert np.sqrt(np.mean((log.T_probe_degC - plant.operating_point.T_degC - T1) ** 2)) > 0.05


@pytest.mark.parametrize("name", list(PLANTS))
def test_round_trip_recovers_the_plant(name, base, program):
    plant, fit = _fit(name, base, program)
    true = plant.plant
    for p in RELATIVE:
        assert fit.estimates[p].value == pytest.approx(getattr(true, p), rel=0.10), p
    for p in DELAYS:
        assert fit.estimates[p].value == pytest.approx(getattr(true, p), abs=0.03), p
    assert fit.estimates["Kp_Z"].value == pytest.approx(true.Kp_Z, abs=1e-3)
    assert fit.robot_phase == (0,)  # the simulated robot applies the even command ticks
    for p in PARAM_NAMES:
        lo, hi = fit.estimates[p].ci95
        assert lo < fit.estimates[p].value < hi
    assert all(o.nrmse < 0.3 for o in fit.outputs.values())


@pytest.mark.parametrize("name", list(PLANTS))
def test_fitted_recipe_gives_the_true_margins(name, base, program):
    plant, fit = _fit(name, base, program)
    fitted = recipe_from_dict(fitted_recipe_table(fit, base), "<fitted>")
    true = recipe_from_dict({**base.raw, "model": {**base.raw["model"], **PLANTS[name]}}, "<true>")
    got, want = analyze_paper_controller(fitted), analyze_paper_controller(true)
    for loop in ("temperature", "force"):
        assert got[loop].gain_margin_db == pytest.approx(want[loop].gain_margin_db, abs=1.0)
        assert got[loop].phase_margin_deg == pytest.approx(want[loop].phase_margin_deg, abs=5.0)


def test_table1_round_trip_and_the_20hz_limit_on_tau_T(base, program):
    """Table 1's tau_T = 0.04 s is below the 50 ms log period: it is the one loose parameter."""
    plant, fit = _fit("table1", base, program)
    for p in RELATIVE:
        if p != "tau_T":
            assert fit.estimates[p].value == pytest.approx(getattr(plant.plant, p), rel=0.10), p
    for p in DELAYS:
        assert fit.estimates[p].value == pytest.approx(getattr(plant.plant, p), abs=0.03), p
    tau = fit.estimates["tau_T"]
    assert tau.value == pytest.approx(0.04, rel=0.25)
    assert (tau.ci95[1] - tau.ci95[0]) / 2 > 0.05 * 0.04  # the interval says it is loose


# ---------------------------------------------------------------- errors
def _synthetic(n=400, rpm_step_at=None, z_step_at=None, seed=0, **over) -> WeldLog:
    """A log with the Table 1 steady-state responses (enough for the pre-fit checks)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.05
    rpm = np.full(n, 2000.0)
    z = np.full(n, 10.5)
    if rpm_step_at is not None:
        rpm[t >= rpm_step_at] += 200.0
    if z_step_at is not None:
        z[t >= z_step_at] += 0.5
    T = 550 + 0.04 * np.roll(rpm - 2000, 8) + 10 * np.roll(z - 10.5, 8) + rng.normal(0, 0.3, n)
    F = 4000 + 500 * np.roll(z - 10.5, 6) + rng.normal(0, 20, n)
    data = {"t_s": t, "rpm_cmd": rpm, "z_cmd_mm": z, "T_probe_degC": T, "F_N": F, **over}
    return WeldLog(
        "synthetic.csv",
        data["t_s"],
        data["rpm_cmd"],
        data["z_cmd_mm"],
        data["T_probe_degC"],
        data["F_N"],
    )


def test_no_step_in_an_input_names_the_parameters(base):
    with pytest.raises(IdentificationError) as err:
        identify([_synthetic(rpm_step_at=5.0)], base)
    msg = str(err.value)
    assert "cannot identify K_F, tau_z, zeta, fn_hz, Td_F, Kp_W: no step in z_cmd_mm" in msg
    assert "rpm_cmd" not in msg.split("no step in z_cmd_mm")[0]


def test_too_short_after_the_step(base):
    with pytest.raises(
        IdentificationError,
        match=r"Kp_W: log too short after the z_cmd_mm steps: the longest is followed by 1\.00 s",
    ):
        identify([_synthetic(rpm_step_at=5.0, z_step_at=19.0)], base)


def test_saturated_sensor_and_command(base):
    log = _synthetic(rpm_step_at=5.0, z_step_at=10.0)
    log.F_N[150:250] = 6000.0
    with pytest.raises(
        IdentificationError,
        match=r"F_N in synthetic.csv holds 6000 exactly from t = 7\.5 to 12\.45 s",
    ):
        identify([log], base)
    pinned = _synthetic(z_step_at=5.0)
    pinned.rpm_cmd[:] = base.limits.rpm_max
    with pytest.raises(
        IdentificationError,
        match=r"no step in rpm_cmd .*sits at \[limits\] rpm_max = 2900 for 100% of the log "
        r"\(saturated\)",
    ):
        identify([pinned], base)
    beyond = _synthetic(rpm_step_at=5.0, z_step_at=10.0)
    beyond.rpm_cmd[100:] = 3100.0
    with pytest.raises(IdentificationError, match=r"rpm_cmd = 3100 rpm at t = 5 s is beyond \[limits\] rpm_max"):
        identify([beyond], base)


def test_given_segments_must_lie_in_the_log(base):
    with pytest.raises(IdentificationError, match="outside the log"):
        identify([_synthetic(rpm_step_at=5.0, z_step_at=10.0)], base, segments=[[(50.0, 60.0)]])


def test_a_step_outside_the_given_segments_is_left_out_not_a_crash(base):
    """Two logs, the second cut before its z* step: that step is in no segment, so it is not used
    (the first log's step, 2 s before its segment ends, is then too short: the check says so)."""
    logs = [_synthetic(rpm_step_at=5.0, z_step_at=10.0), _synthetic(rpm_step_at=5.0, z_step_at=10.0, seed=1)]
    with pytest.raises(IdentificationError, match=r"log too short after the z_cmd_mm steps.*followed by 2\.05 s"):
        identify(logs, base, segments=[[(0.0, 12.0)], [(0.0, 8.0)]])


# ---------------------------------------------------------------- command line
def test_cli_workflow_plan_simulate_identify_analyze(tmp_path, capsys):
    """plan-steps -> simulate --program --log -> identify --json --out --plot -> analyze."""
    plant_path = tmp_path / "plant.toml"
    base = load_recipe()
    plant_path.write_text(tomli_w.dumps({**base.raw, "plant": PLANTS["thermal"]}))
    plan, log, out, png = (tmp_path / n for n in ("plan.toml", "log.csv", "fitted.toml", "fit.png"))
    assert main(["plan-steps", "--out", str(plan)]) == 0
    assert (
        main(
            [
                "simulate",
                "--program",
                str(plan),
                "--recipe",
                str(plant_path),
                "--log",
                str(log),
                "--seed",
                "3",
            ]
        )
        == 0
    )
    capsys.readouterr()
    cmd = ["identify", str(log), "--timing", "recipe", "--json", "--out", str(out), "--plot", str(png)]
    assert main(cmd) == 0
    doc = json.loads(capsys.readouterr().out)
    assert list(doc["model"]) == list(PARAM_NAMES)
    for name, entry in doc["model"].items():
        lo, hi = entry["ci95"]
        assert lo < entry["value"] < hi, name
    assert doc["model"]["Kp_W"]["value"] == pytest.approx(0.3, rel=0.1)
    assert set(doc["fit"]["nrmse"]) == {"T_probe_degC", "F_N"} and doc["fit"]["segments"]
    fitted = load_recipe(out)
    assert fitted.model.Kp_T == pytest.approx(0.055, rel=0.1)
    assert fitted.operating_point == base.operating_point and fitted.limits == base.limits
    assert png.stat().st_size > 10_000
    assert main(["analyze", "--recipe", str(out), "--json"]) == 0
    margins = json.loads(capsys.readouterr().out)
    true = analyze_paper_controller(recipe_from_dict({**base.raw, "model": {**base.raw["model"], **PLANTS["thermal"]}}))
    for loop in ("temperature", "force"):
        assert margins[loop]["gain_margin_db"] == pytest.approx(true[loop].gain_margin_db, abs=1.0)
        assert margins[loop]["phase_margin_deg"] == pytest.approx(true[loop].phase_margin_deg, abs=5.0)


def test_cli_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,rpm_cmd,z_cmd_mm,T_probe_degC\n" + "\n".join(f"{0.05 * k},2000,10.5,550" for k in range(20)))
    assert main(["identify", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.csv" in err and "missing column F_N" in err
    assert main(["identify", str(bad), "--segment", "5"]) == 2
    assert "expected T0:T1" in capsys.readouterr().err
