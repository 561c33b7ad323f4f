"""``fswmpc compare`` and the limits of every controller in every scenario."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fswmpc.cli import main
from fswmpc.commands.common import CLIError
from fswmpc.commands.compare import DEFAULT_CONTROLLERS, format_table, parse_controllers, plot_path
from fswmpc.scenarios import SCENARIOS
from tests.closed_loop_runs import run

CONTROLLERS = ("integral", "smith", "mpc")


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_no_controller_leaves_the_limits_in_any_scenario(scenario):
    for c in CONTROLLERS:
        m = run(scenario, c).metrics
        assert m.limit_violations == 0, (scenario, c)
        assert m.guard_interventions == 0, (scenario, c)  # the controllers limit themselves


def test_compare_json_lists_simulate_objects_with_solve_times(capsys):
    assert main(["compare", "--scenario", "fig21", "--controllers", "integral,mpc", "--json"]) == 0
    objs = json.loads(capsys.readouterr().out)
    assert [o["controller"] for o in objs] == ["integral", "mpc"]
    assert all(o["scenario"] == "fig21" and "metrics" in o and o["purpose"] == "tracking" for o in objs)
    assert objs[0]["solve_ms_p50"] is None and objs[0]["solve_ms_p99"] is None
    assert 0 < objs[1]["solve_ms_p50"] <= objs[1]["solve_ms_p99"]
    # the same runs as `simulate` (same seed): identical metrics for the integral law; the
    # MPC's may differ if a solve overran its wall-clock budget on a busy machine
    assert objs[0]["metrics"] == run("fig21", "integral").to_json()["metrics"]
    assert objs[1]["metrics"].keys() == objs[0]["metrics"].keys()


def test_compare_table_has_one_row_per_controller_and_writes_the_plot(capsys, tmp_path):
    png = tmp_path / "cmp.png"
    code = main(["compare", "--scenario", "fig23b", "--duration", "8", "--plot", str(png)])
    assert code == 0
    out = capsys.readouterr().out.splitlines()
    header = next(i for i, line in enumerate(out) if line.startswith("controller"))
    default = DEFAULT_CONTROLLERS.split(",")
    rows = [line.split()[0] for line in out[header + 1 : header + 1 + len(default)]]
    assert rows == default and "integral_ff" in rows
    assert "F end" in out[header] and "lag T" not in out[header]  # no sinusoid in fig23b
    assert png.stat().st_size > 10_000


def test_plot_names_for_all_scenarios():
    assert plot_path("out/cmp.png", "fig29", many=False) == "out/cmp.png"
    assert plot_path("out/cmp.png", "fig29", many=True) == "out/cmp_fig29.png"
    assert plot_path("cmp", "fig21", many=True) == "cmp_fig21.png"


def test_table_marks_missing_values():
    text = format_table([run("fig21", "integral"), run("fig21", "mpc")])
    lines = text.splitlines()
    assert lines[1].split()[0] == "integral" and lines[1].split()[-1] == "-"
    assert np.isfinite(float(lines[2].split()[-1]))


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--controllers", "integral,pid"], "unknown controller 'pid'"),
        (["--controllers", "mpc,mpc"], "twice"),
        (["--controllers", ","], "at least one"),
        (["--scenario", "fig99"], "unknown scenario"),
        (["--duration", "2"], "settling window"),
    ],
)
def test_user_errors_are_one_line_exit_2(argv, message, capsys):
    base = {"--scenario": "fig21", "--controllers": "integral"}
    args = dict(base)
    for k, v in zip(argv[::2], argv[1::2], strict=True):
        args[k] = v
    flat = [x for kv in args.items() for x in kv]
    assert main(["compare", *flat]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_parse_controllers_keeps_order():
    assert parse_controllers(" mpc, integral ") == ["mpc", "integral"]
    with pytest.raises(CLIError):
        parse_controllers("integral,foo")


@pytest.mark.parametrize("controller", ["smith", "mpc"])
def test_simulate_runs_the_new_controllers(controller, capsys):
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "fig21",
                "--controller",
                controller,
                "--duration",
                "12",
                "--json",
            ]
        )
        == 0
    )
    obj = json.loads(capsys.readouterr().out)
    assert obj["controller"] == controller and obj["metrics"]["limit_violations"] == 0
