"""The multi-stage MPC against do-mpc's multi-stage MPC on the same problem, in one run.

do-mpc (https://www.do-mpc.com) is the reference implementation of scenario-tree robust
MPC: it writes the tree as one NLP and solves it with IPOPT. Here both controllers run in
the same simulated cell, on the same scenario, plant and noise seed, with the same
scenario plants (the recipe's ``[uncertainty]`` corners over ``robust_keys`` plus the
nominal, in the shared padded state layout), the same Kalman filters, horizon, output
weights, bounds and rate limits; the per-step time and the closed-loop metrics are
printed side by side. do-mpc is an optional benchmark extra (``pip install -e '.[bench]'``);
without it this script says so and exits.

What the do-mpc problem is (its standard form; the differences are the formulation's,
not the solver's): the tree branches at the first step (``n_robust = 1``; fswmpc's
``[controller.mpc_robust]`` shares the moves of its ``robust_horizon_s``, 0.3 s); one move
per period (no move blocking); the moves are
penalised as such (``rterm``), without fswmpc's reference moves; the tree's root is one
state, the first scenario's estimate (do-mpc's scenarios share their initial state);
the ceilings are do-mpc soft constraints (linear penalty). Both loops must be closed
(the default scenario fig26).

    python benchmarks/dompc_compare.py                       # fig26, 20 s
    python benchmarks/dompc_compare.py --robust-keys K_F,Kp_T --plant K_F=650
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fswmpc.controllers.mpc import MPCController, RobustMPCController  # noqa: E402
from fswmpc.controllers.mpc.scenarios import scenario_models  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import default_recipe_path, recipe_from_dict  # noqa: E402
from fswmpc.scenarios import get_scenario  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402


class DoMPCController(RobustMPCController):
    """The multi-stage MPC's observers, previews and fallback, with do-mpc (IPOPT) as the optimiser."""

    name = "mpc_robust"  # reads [controller.mpc_robust]

    def _start(self, t_s, meas) -> None:
        super()._start(t_s, meas)  # previews, observers, OSQP (unused)
        if not all(self.closed):
            raise SystemExit("dompc_compare: the scenario must close both loops (e.g. fig26)")
        self._mpc = self._build_dompc()

    def _build_dompc(self):
        import casadi as ca
        import do_mpc

        prm, Ts, Ny = self.params, self.Ts, self.Ny
        augs = scenario_models(self.scenarios.plants, Ts)
        nx = augs[0].nx
        model = do_mpc.model.Model("discrete")
        x = model.set_variable("_x", "x", (nx, 1))
        uc = model.set_variable("_x", "uc", (2, 1))  # the last command: rate limits as bounds on du
        du = model.set_variable("_u", "du", (2, 1))
        theta = model.set_variable("_p", "theta")
        rT = model.set_variable("_tvp", "rT")
        rF = model.set_variable("_tvp", "rF")

        def pick(mats):
            return sum(ca.if_else(theta == s, 1.0, 0.0) * ca.DM(m) for s, m in enumerate(mats))

        A, B, C = pick([a.A for a in augs]), pick([a.B for a in augs]), pick([a.C for a in augs])
        u_in = uc + du
        xn = A @ x + B @ u_in
        model.set_rhs("x", xn)
        model.set_rhs("uc", u_in)
        y = C @ x
        model.set_expression("T", y[0])
        model.set_expression("F", y[1])
        model.setup()

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = Ny
        mpc.settings.t_step = Ts
        mpc.settings.n_robust = 1
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
        eT = (model.aux["T"] - rT) / prm.T_scale_degC
        eF = (model.aux["F"] - rF) / prm.F_scale_N
        mpc.set_objective(lterm=prm.weight_T * eT**2 + prm.weight_F * eF**2, mterm=ca.DM(0.0))
        L = self.recipe.limits
        rate = np.array([L.rpm_rate, L.z_rate]) * Ts
        mpc.set_rterm(du=np.array([prm.weight_move_rpm, prm.weight_move_z]) / rate**2)
        mpc.bounds["lower", "_u", "du"] = -rate
        mpc.bounds["upper", "_u", "du"] = rate
        mpc.bounds["lower", "_x", "uc"] = self.lo_dev
        mpc.bounds["upper", "_x", "uc"] = self.hi_dev
        hi = self.ceilings - self.y0
        w_T, w_F = prm.slack_weights
        mpc.set_nl_cons("T_ceil", model.aux["T"], ub=hi[0], soft_constraint=True, penalty_term_cons=w_T)
        mpc.set_nl_cons("F_ceil", model.aux["F"], ub=hi[1], soft_constraint=True, penalty_term_cons=w_F)
        mpc.set_uncertainty_values(theta=np.arange(len(augs), dtype=float))
        template = mpc.get_tvp_template()

        def tvp(_t_now):
            rT_w, rF_w = self.ref[0].window(self._k), self.ref[1].window(self._k)
            for j in range(Ny + 1):
                template["_tvp", j, "rT"] = rT_w[min(j, Ny - 1)]
                template["_tvp", j, "rF"] = rF_w[min(j, Ny - 1)]
            return template

        mpc.set_tvp_fun(tvp)
        mpc.setup()
        mpc.x0 = np.zeros(nx + 2)
        mpc.set_initial_guess()
        return mpc

    def _solve(self):
        x0 = np.concatenate([self.observers[0].x, self._u])
        du = np.asarray(self._mpc.make_step(x0)).ravel()
        stats = self._mpc.solver_stats
        status = str(stats.get("return_status", ""))
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(du))
        return (du if ok else None), (0.0, 0.0), int(stats.get("iter_count", 0)), status


def row(name: str, res) -> str:
    tr, m = res.trace, res.metrics
    step = tr["step_ms"]
    return (
        f"{name:<22} {np.median(step):8.2f} {np.percentile(step, 99):8.2f} {step.max():8.1f}"
        f" {m.iae_T:8.1f} {m.iae_F:9.0f} {m.max_abs_err_T:7.1f} {m.max_abs_err_F:7.0f}"
        f" {m.fallback_steps:5d} {m.limit_violations:4d}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="fig26")
    ap.add_argument("--duration", type=float, default=20.0, help="closed-loop seconds (default 20)")
    ap.add_argument("--robust-keys", default="Kp_T,K_F,fn_hz", help="scenario corners (default: 8 + nominal)")
    ap.add_argument("--plant", default="", help="[plant] overrides, e.g. 'K_F=650,fn_hz=0.6'")
    args = ap.parse_args(argv)
    try:
        import do_mpc  # noqa: F401
    except ImportError:
        print("dompc_compare: do-mpc is not installed; install the benchmark extra: pip install -e '.[bench]'")
        return 0

    data = load_toml(default_recipe_path())
    keys = [k for k in args.robust_keys.split(",") if k]
    data.setdefault("controller", {})["mpc_robust"] = {"robust_keys": keys}
    data["plant"] = {k: float(v) for k, v in (kv.split("=") for kv in args.plant.split(",") if kv)}
    recipe = recipe_from_dict(data, "dompc_compare")
    sc = get_scenario(args.scenario, recipe)
    sc = dataclasses.replace(sc, settle_s=min(sc.settle_s, 0.5 * args.duration)).with_duration(args.duration)
    ours = RobustMPCController(recipe)
    print(
        f"{sc.name} for {sc.duration_s:g} s, {len(ours.scenarios)} scenarios ({', '.join(ours.scenarios.labels)}), "
        f"[plant] {data['plant'] or 'nominal'}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    head = f"{'step p50':>8} {'p99':>8} {'max ms':>8} {'IAE T':>8} {'IAE F':>9} {'|eT|':>7} {'|eF|':>7}"
    print(f"{'controller':<22} {head} fallb viol")
    results = {}
    for name, ctrl in (
        ("mpc (nominal)", MPCController(recipe)),
        ("mpc_robust (OSQP)", ours),
        ("do-mpc (IPOPT)", DoMPCController(recipe)),
    ):
        t0 = time.perf_counter()
        results[name] = simulate(recipe, sc, ctrl)
        print(row(name, results[name]), f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    a = np.median(results["do-mpc (IPOPT)"].trace["step_ms"])
    b = np.median(results["mpc_robust (OSQP)"].trace["step_ms"])
    print(f"per-step time, median: do-mpc / mpc_robust = {a / b:.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
