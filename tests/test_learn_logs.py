"""fswmpc learn checks that the newest log was welded with the recipe it is given."""

from __future__ import annotations

from fswmpc.cli import main
from fswmpc.recipe import default_recipe_path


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
