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

``--controller nmpc``: the nonlinear MPC (``[controller.nmpc]``: the linear model followed by
the [cell]'s softening, one Gauss-Newton SQP step per period, its QP on the section's solver) against do-mpc solving the
same nonlinear problem to convergence with IPOPT at every step: the same augmented linear model
and Kalman filter (fed the unsoftened force), the same softening map ``F = s(T_probe)
(F_lin0 + F_lin) - F0`` written with the same CasADi expression, the same ramped force target,
weights, scales, bounds and rate limits. do-mpc's standard form again differs in the formulation,
not the model: one move per period, the moves penalised as such (``rterm``), soft ceilings with a
linear penalty, no scenario tree (``n_robust = 0``); an open loop's command is held at its value
(fig22's spindle at 2300 rpm; a scenario whose open-loop program moves is refused). The
per-step time ratio is measured in the same run, on the same noise seed.

    python benchmarks/dompc_compare.py                       # fig26, 20 s
    python benchmarks/dompc_compare.py --robust-keys K_F,Kp_T --plant K_F=650
    python benchmarks/dompc_compare.py --controller nmpc --scenario fig22 --plant Kp_T=0.06,K_F=700,fn_hz=0.5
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
from fswmpc.controllers.nmpc import NMPCController  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import default_recipe_path, recipe_from_dict  # noqa: E402
from fswmpc.scenarios import get_scenario  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402


class DoMPCController(RobustMPCController):
    """The multi-stage MPC's observers, previews and fallback, with do-mpc (IPOPT) as the optimiser."""

    name = "mpc_robust"  # reads [controller.mpc_robust]

    def _start(self, t_s, meas) -> None:
        super()._start(t_s, meas)  # previews, observers, the QP solver (unused)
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


class DoMPCNonlinear(NMPCController):
    """The nonlinear MPC's observer, previews and fallback, with do-mpc (IPOPT) solving its nonlinear
    problem to convergence every step instead of one SQP step."""

    def _start(self, t_s, meas) -> None:
        super()._start(t_s, meas)  # previews, observer, the QP pattern (unused)
        for ch, closed in enumerate(self.closed):
            prog = (self.plan.rpm_program, self.plan.z_program)[ch]
            if not closed and (len(prog.points) > 1 or prog.sine is not None):
                raise SystemExit("dompc_compare --controller nmpc: an open loop's program must be constant")
        self._mpc = self._build_dompc()

    def _build_dompc(self):
        import casadi as ca
        import do_mpc

        prm, Ts, Ny, aug = self.params, self.Ts, self.Ny, self.aug
        model = do_mpc.model.Model("discrete")
        x = model.set_variable("_x", "x", (aug.nx, 1))
        uc = model.set_variable("_x", "uc", (2, 1))  # the last command: rate limits as bounds on du
        du = model.set_variable("_u", "du", (2, 1))
        rT = model.set_variable("_tvp", "rT")
        rF = model.set_variable("_tvp", "rF")
        org = model.set_variable("_tvp", "origin", (3, 1))  # probe degC, unsoftened F, measured F at start
        u_in = uc + du
        model.set_rhs("x", ca.DM(aug.A) @ x + ca.DM(aug.B) @ u_in)
        model.set_rhs("uc", u_in)
        y = ca.DM(aug.C) @ x
        F = self.softening.symbolic(org[0] + y[0]) * (org[1] + y[1]) - org[2]  # the problem's own map
        model.set_expression("T", y[0])
        model.set_expression("F", F)
        model.setup()

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = Ny
        mpc.settings.t_step = Ts
        mpc.settings.n_robust = 0
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
        wT = prm.weight_T if self.closed[0] else 0.0
        wF = prm.weight_F if self.closed[1] else 0.0
        eT = (model.aux["T"] - rT) / prm.T_scale_degC
        eF = (model.aux["F"] - rF) / prm.F_scale_N
        mpc.set_objective(lterm=wT * eT**2 + wF * eF**2, mterm=ca.DM(0.0))
        L = self.recipe.limits
        rate = np.array([L.rpm_rate, L.z_rate]) * Ts
        mpc.set_rterm(du=np.array([prm.weight_move_rpm, prm.weight_move_z]) / rate**2)
        open_ = ~np.array(self.closed)
        mpc.bounds["lower", "_u", "du"] = np.where(open_, 0.0, -rate)  # an open loop's command is held
        mpc.bounds["upper", "_u", "du"] = np.where(open_, 0.0, rate)
        mpc.bounds["lower", "_x", "uc"] = self.lo_dev
        mpc.bounds["upper", "_x", "uc"] = self.hi_dev
        hi = self._p[self.prob.layout.y_hi]
        w_T, w_F = prm.slack_weights
        if self.closed[0] or prm.ceiling_T_by_z:
            mpc.set_nl_cons("T_ceil", model.aux["T"], ub=hi[0], soft_constraint=True, penalty_term_cons=w_T)
        if self.closed[1]:
            mpc.set_nl_cons("F_ceil", model.aux["F"], ub=hi[1], soft_constraint=True, penalty_term_cons=w_F)
        template = mpc.get_tvp_template()

        def tvp(_t_now):
            rT_w, rF_w = self.ref[0].window(self._k), self.ref[1].window(self._k)
            for j in range(Ny + 1):
                template["_tvp", j, "rT"] = rT_w[min(j, Ny - 1)]
                template["_tvp", j, "rF"] = rF_w[min(j, Ny - 1)]
                template["_tvp", j, "origin"] = self.origin
            return template

        mpc.set_tvp_fun(tvp)
        mpc.setup()
        mpc.x0 = np.zeros(aug.nx + 2)
        mpc.set_initial_guess()
        return mpc

    def _sqp(self, p):
        lay = self.prob.layout
        x0 = np.concatenate([p[lay.xa], p[lay.u_prev]])
        du = np.asarray(self._mpc.make_step(x0)).ravel()
        stats = self._mpc.solver_stats
        status = str(stats.get("return_status", ""))
        if not (bool(stats.get("success", False)) and np.all(np.isfinite(du))):
            return None, int(stats.get("iter_count", 0)), status
        w = np.zeros(self.prob.n)  # the first moves in the problem's units; the rest is do-mpc's
        for ch, i in enumerate(self.prob.first):
            if i is not None:
                w[i] = du[ch] / self.prob.scale[ch]
        return w, int(stats.get("iter_count", 0)), status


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
    ap.add_argument(
        "--controller",
        default="mpc_robust",
        choices=("mpc_robust", "nmpc"),
        help="the multi-stage MPC (default) or the nonlinear MPC, each against do-mpc on its problem",
    )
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
    if args.controller == "nmpc":
        return _nonlinear(recipe, sc, data)
    ours = RobustMPCController(recipe)
    print(
        f"{sc.name} for {sc.duration_s:g} s, {len(ours.scenarios)} scenarios ({', '.join(ours.scenarios.labels)}), "
        f"[plant] {data['plant'] or 'nominal'}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    label = f"mpc_robust ({ours.params.solver.upper()})"
    results = _run_all(
        recipe,
        sc,
        (
            ("mpc (nominal)", MPCController(recipe)),
            (label, ours),
            ("do-mpc (IPOPT)", DoMPCController(recipe)),
        ),
    )
    a = np.median(results["do-mpc (IPOPT)"].trace["step_ms"])
    b = np.median(results[label].trace["step_ms"])
    print(f"per-step time, median: do-mpc / mpc_robust = {a / b:.0f}x")
    return 0


def _run_all(recipe, sc, controllers) -> dict:
    head = f"{'step p50':>8} {'p99':>8} {'max ms':>8} {'IAE T':>8} {'IAE F':>9} {'|eT|':>7} {'|eF|':>7}"
    print(f"{'controller':<22} {head} fallb viol")
    results = {}
    for name, ctrl in controllers:
        t0 = time.perf_counter()
        results[name] = simulate(recipe, sc, ctrl)
        print(row(name, results[name]), f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    return results


def _nonlinear(recipe, sc, data) -> int:
    """nmpc (one SQP step, its QP on the section's solver) against do-mpc (IPOPT to convergence) on the same
    nonlinear problem."""
    print(
        f"{sc.name} for {sc.duration_s:g} s, nonlinear problem ([controller.nmpc], the [cell]'s softening), "
        f"[plant] {data['plant'] or 'nominal'}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    nmpc = NMPCController(recipe)
    label = f"nmpc ({nmpc.params.solver.upper()}, RTI)"
    results = _run_all(recipe, sc, ((label, nmpc), ("do-mpc (IPOPT)", DoMPCNonlinear(recipe))))
    ours, theirs = (results[k].trace["step_ms"] for k in (label, "do-mpc (IPOPT)"))
    print(
        f"per-step time, do-mpc / nmpc: median {np.median(theirs) / np.median(ours):.0f}x, "
        f"p99 {np.percentile(theirs, 99) / np.percentile(ours, 99):.0f}x; "
        f"load average after {os.getloadavg()[0]:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
