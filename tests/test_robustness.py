"""Robustness sweeps: the linear stability verdict, reproducible draws on any number of workers,
summaries, the worst draws as recipes that replay exactly, and the command line."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from fswmpc.analysis import analyze_paper_controller
from fswmpc.cli import main
from fswmpc.loop import simulate
from fswmpc.recipe import load_recipe, recipe_from_dict, recipe_path
from fswmpc.robustness.linear import linear_verdict, noise_gains
from fswmpc.robustness.summary import draw_recipe_text, summarize, sweep_json
from fswmpc.robustness.sweep import SweepSpec, run_sweep
from fswmpc.scenarios import Scenario, get_scenario
from fswmpc.schema import load_toml
from fswmpc.signals import Profile


@pytest.fixture(scope="module")
def recipe():
    return load_recipe()


def with_gains(recipe, name: str, **gains):
    ctrl = dataclasses.replace(recipe.controller(name), **gains)
    return dataclasses.replace(recipe, controllers={**recipe.controllers, name: ctrl})


@pytest.mark.parametrize("loop, key", [("temperature", "Kc_T"), ("force", "Kc_F")])
def test_the_linear_verdict_breaks_where_the_exact_delay_gain_margin_says(recipe, loop, key):
    """The discrete closed loop goes unstable at the gain the continuous exact-delay margin predicts
    (within what sampling the loop at 20 Hz changes)."""
    loops = (loop == "temperature", loop == "force")
    gm_db = analyze_paper_controller(recipe)[loop].gain_margin_db
    nominal = getattr(recipe.controller("integral"), key)
    predicted = nominal * 10 ** (gm_db / 20)

    def radius_minus_one(gain):
        return linear_verdict(with_gains(recipe, "integral", **{key: gain}), "integral", recipe.model, loops).radius - 1

    critical = brentq(radius_minus_one, nominal, 3 * predicted, xtol=1e-9 * nominal)
    assert critical == pytest.approx(predicted, rel=0.03)


def test_every_controller_is_stable_on_its_model_and_a_stiff_plant_breaks_the_integral_force_loop(recipe):
    for name in ("integral", "smith", "mpc"):
        assert linear_verdict(recipe, name, recipe.model).stable, name
    stiff = recipe.model.replace(K_F=4 * recipe.model.K_F)  # 12 dB more loop gain than the 9.6 dB margin
    assert not linear_verdict(recipe, "integral", stiff, (False, True)).stable
    # and the simulated cell agrees: the force oscillation grows instead of settling
    plant = dataclasses.replace(recipe, plant=stiff)
    res = simulate(plant, get_scenario("fig23a", plant).with_duration(20.0), "integral")
    t, e = res.trace["t_s"], res.trace["F_ref_N"] - res.trace["F_N"]
    early = np.ptp(e[(t > 5) & (t < 10)])
    late = np.ptp(e[(t > 15) & (t < 20)])
    assert late > 2 * early


def small_spec(samples=3, controllers=("integral", "mpc"), scenarios=("fig23a",), seed=5) -> SweepSpec:
    return SweepSpec(load_toml(recipe_path(None)), "paper", controllers, scenarios, samples, seed)


@pytest.mark.parametrize("controller", ["integral", "mpc"])
def test_the_noise_gain_is_what_a_simulated_weld_passes_from_the_force_sensor_to_the_process(recipe, controller):
    """Constant set-points, no disturbance: the process force moves only on the sensors' noise,
    and its rms is the linear noise gain times the measured noise's rms. The spindle-frequency
    ripple is switched off: what the revolution average leaves of it is not white (lag-3
    correlation 0.4), and the gain is per unit of white noise."""
    cell = dataclasses.replace(recipe.cell, F_ripple_N=0.0, T_ripple_probe_degC=0.0, T_ripple_shoulder_degC=0.0)
    recipe = dataclasses.replace(recipe, cell=cell)
    quiet = Scenario(
        name="quiet",
        title="constant set-points, no disturbance",
        duration_s=60.0,
        settle_s=5.0,
        loops="both",
        T_ref=Profile.constant(550.0),
        F_ref=Profile.constant(4000.0),
    )
    tr = simulate(recipe, quiet, controller, seed=4).trace
    w = tr["t_s"] >= quiet.settle_s
    process = tr["F_true_N"][w] - 4000.0
    noise = (tr["F_N"] - tr["F_true_N"])[w]
    measured = np.std(process) / np.std(noise)
    g = noise_gains(recipe, controller, recipe.model)
    assert measured == pytest.approx(g[1, 1], rel=0.15), (measured, g)
    # the faster loop passes more: the MPC's force loop against the paper's slow integral one
    assert noise_gains(recipe, "mpc", recipe.model)[1, 1] > 1.3 * noise_gains(recipe, "integral", recipe.model)[1, 1]


def test_the_noise_gain_of_an_open_loop_is_zero_and_of_an_unstable_one_infinite(recipe):
    g = noise_gains(recipe, "mpc", recipe.model, (True, False))
    assert g[1, 1] == 0.0 and g[1, 0] == 0.0  # z* is held: the process force never moves
    assert g[0, 0] > 0.1  # the temperature loop passes its own sensor's noise
    stiff = recipe.model.replace(K_F=recipe.model.K_F * 4.0)
    assert not linear_verdict(recipe, "integral", stiff, (False, True)).stable
    assert np.all(np.isinf(noise_gains(recipe, "integral", stiff, (False, True))))


def test_a_sweep_gives_the_same_figures_on_one_or_two_workers():
    spec = small_spec()
    one = run_sweep(spec, workers=1)
    two = run_sweep(spec, workers=2)
    assert [d.index for d in two.draws] == [0, 1, 2]
    assert one.draws == two.draws
    # the plants differ from draw to draw, the controllers of one draw meet the same plant and noise
    assert len({tuple(d.plant.values()) for d in one.draws}) == 3
    assert all(len({r.controller for r in d.runs}) == 2 for d in one.draws)


def test_an_interrupted_sweep_keeps_the_draws_that_finished():
    spec = small_spec(samples=4, controllers=("integral",))

    def stop_after_two(done, total):
        if done == 2:
            raise KeyboardInterrupt

    res = run_sweep(spec, workers=1, progress=stop_after_two)
    assert res.interrupted and [d.index for d in res.draws] == [0, 1]
    full = run_sweep(spec, workers=1)
    assert res.draws == full.draws[:2]
    assert summarize(res)[0].runs == 2


def test_summary_fractions_and_the_worst_draw_replays_exactly(tmp_path):
    spec = small_spec(samples=3, controllers=("integral",), scenarios=("fig29",))
    res = run_sweep(spec, workers=1)
    (s,) = summarize(res)
    runs = res.runs
    assert s.runs == 3
    assert s.inside == sum(r.excursion_s == 0 for r in runs) / 3
    assert s.stats["peak_T_degC"]["worst"] == max(r.peak_T_degC for r in runs)
    worst_draw, scenario, err = s.worst_draws[0]
    worst = next(r for r in runs if r.draw == worst_draw)
    assert err == pytest.approx(max(worst.peak_T_degC / 10.0, worst.peak_F_N / 250.0))
    path = tmp_path / "worst.toml"
    path.write_text(draw_recipe_text(spec, worst_draw, "test", scenario))
    replay = load_recipe(path)
    assert replay.model == load_recipe().model  # the controllers keep the model
    again = simulate(replay, get_scenario(scenario, replay), "integral")
    # the sweep's batched engine agrees with the per-draw replay to round-off (tests/test_batch_agreement.py)
    assert worst.metrics == pytest.approx({k: again.metrics.as_dict()[k] for k in worst.metrics}, rel=1e-9)
    assert again.verdict.ok == worst.ok  # the replay's weld verdict is the sweep's
    data = sweep_json(res, [s])
    json.dumps(data, allow_nan=False)
    assert data["ranking"] == ["integral"] and len(data["draws"]) == 3
    # every run carries its weld verdict; the summary counts them; "stable" says it is the linear one
    kept = [r for d in data["draws"] for r in d["runs"]]
    assert all({"ok", "runaway", "would_abort", "rules", "peak_process_T_degC"} <= r["verdict"].keys() for r in kept)
    assert all("linear_stable" in r and "stable" not in r for r in kept)
    summary = data["summary"][0]
    assert summary["fraction_ok"] == sum(r["verdict"]["ok"] for r in kept) / 3 == s.ok
    assert summary["fraction_runaway"] == 0.0 and summary["fraction_would_abort"] == 0.0
    assert len(summary["bad_runs"]) == sum(not r["verdict"]["ok"] for r in kept)


def test_robustness_command_json_and_out(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(
        [
            "robustness",
            "--samples",
            "2",
            "--scenarios",
            "fig23a",
            "--controllers",
            "integral,smith",
            "--workers",
            "1",
            "--json",
            "--out",
            str(out),
            "--plot",
            str(tmp_path / "r.png"),
        ]
    )
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["samples"] == 2 and data["scenarios"] == ["fig23a"]
    assert {s["controller"] for s in data["summary"]} == {"integral", "smith"}
    assert (tmp_path / "r.png").stat().st_size > 10_000
    written = sorted(p.name for p in out.iterdir())
    assert "sweep.json" in written and "worst-integral-1.toml" in written
    recipe_from_dict(load_toml(out / "worst-smith-1.toml"))


@pytest.mark.parametrize(
    "args, words",
    [
        (["--samples", "0"], "--samples 0"),
        (["--scenarios", "fig99"], "unknown scenario 'fig99'"),
        (["--scenarios", "fig22,fig22"], "twice"),
        (["--controllers", "pid"], "unknown controller 'pid'"),
        (["--scheduler", "10.0.0.5:8786"], "tcp://host:8786"),
        (["--workers", "0"], "--workers 0"),
        (["--seed", "-1"], "--seed -1"),
    ],
)
def test_robustness_bad_arguments_are_one_line_errors(args, words, capsys):
    assert main(["robustness", *args]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


def test_scenarios_that_do_not_fit_the_machine_are_left_out_or_refused(tmp_path, capsys):
    """Mapped onto the mill's stiffness every paper experiment fits it; on a mill whose z* window
    is narrower than fig23b's and fig27's mapped surface changes those two do not, and a recipe's
    own scenario resting beyond its z* limit is refused by name."""
    import dataclasses

    import tomli_w

    from fswmpc.commands.robustness import scenario_list
    from fswmpc.recipe import recipe_path
    from fswmpc.schema import load_toml

    mill = load_recipe("cnc_mill")
    assert scenario_list("all", mill)[1] == {}
    narrow = dataclasses.replace(mill, limits=dataclasses.replace(mill.limits, z_min_mm=5.1, z_max_mm=5.3))
    names, skipped = scenario_list("all", narrow)
    assert set(skipped) == {"fig23b", "fig27"} and set(names) == {
        "fig21",
        "fig22",
        "fig23a",
        "fig25",
        "fig26",
        "fig29",
        "corner",
    }
    assert "surface change exceeds the whole z* range" in skipped["fig27"]
    assert scenario_list("all", load_recipe())[1] == {}
    data = load_toml(recipe_path(None))
    data["scenario"] = {"deep": {"duration_s": 5.0, "loops": "force", "op_z_mm": 20.0}}
    path = tmp_path / "deep.toml"
    path.write_text(tomli_w.dumps(data))
    assert main(["robustness", "--recipe", str(path), "--scenarios", "deep", "--samples", "1"]) == 2
    assert "deep does not fit deep.toml: its z* 20 mm is outside [limits]" in capsys.readouterr().err


def test_ctrl_c_on_a_local_pool_keeps_the_finished_draws(tmp_path):
    """Ctrl-C reaches the whole process group (parent and workers): the parent keeps what finished."""
    import os
    import signal
    import subprocess
    import sys
    import time

    def interrupted_after(wait_s: float, out: Path) -> tuple[subprocess.Popen, str, dict]:
        cmd = [sys.executable, "-m", "fswmpc", "robustness", "--samples", "200", "--scenarios", "fig22"]
        # a task per draw: some finish before the interrupt (a batched task is a chunk of draws)
        cmd += ["--controllers", "integral", "--workers", "2", "--engine", "single", "--out", str(out)]
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        try:
            time.sleep(wait_s)  # imports and a few draws of 0.3 s (far more on a busy host)
            os.killpg(proc.pid, signal.SIGINT)
            stdout, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        return proc, stdout, json.loads((out / "sweep.json").read_text())

    for attempt, wait_s in enumerate((4.0, 12.0, 30.0)):  # a busy host may finish no draw in 4 s: wait longer
        proc, stdout, data = interrupted_after(wait_s, tmp_path / f"out{attempt}")
        if data["draws_finished"] > 0:
            break
    assert proc.returncode == 130
    assert data["interrupted"] and 0 < data["draws_finished"] < 200
    assert "(interrupted: the draws that finished)" in stdout
    indices = [d["draw"] for d in data["draws"]]
    assert indices == sorted(indices)
