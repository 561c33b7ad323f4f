"""``fswmpc weld`` and ``fswmpc cell`` as programs: every way a weld ends prints a summary, never a traceback.

The welds run as real subprocesses against their own virtual cells, started
together (a module fixture) so the whole file takes about two welds' time. They
weld with the paper's recipe but the fastest exit it allows (``FAST_EXIT``: the
exit's 4 s of ramps at the shipped rates are shown elsewhere, the order and the
confirmations here), except the README's fault example, run as the README gives it.
Commands that start no weld run in this process (``fswmpc.cli.main``).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FAST_EXIT = {
    "retract_rate_mm_s = 5.0": "retract_rate_mm_s = 50.0",
    "spindle_stop_rate_rpm_s = 1000.0": "spindle_stop_rate_rpm_s = 20000.0",
}


@pytest.fixture(scope="module")
def fast_exit(tmp_path_factory) -> str:
    """The paper's recipe file with the fastest exit it allows."""
    from fswmpc.recipe import recipe_text

    text = recipe_text()
    for old, new in FAST_EXIT.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("recipe") / "fast-exit.toml"
    path.write_text(text)
    return str(path)


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    """``fswmpc ARGS`` in this process: exit code, stdout, stderr."""
    from fswmpc.cli import main

    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def _popen(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "fswmpc", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )


def _rows(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


class _Job:
    """One ``fswmpc`` program of the fixture: stdout and stderr to files, or all three on a pseudo-terminal."""

    def __init__(self, key: str, args: list[str], tmp: Path, tty: bool = False):
        self.key, self.log = key, tmp / f"{key}.csv"
        self.signalled = False
        cmd = [sys.executable, "-m", "fswmpc", *args, "--log", str(self.log)]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.tty_out = bytearray()
        self.reader = None
        if tty:  # a real pseudo-terminal as the operator's terminal, drained as the view draws
            env.update(COLUMNS="120", TERM="xterm")
            master, slave = os.openpty()
            self.proc = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, env=env)
            os.close(slave)
            self.reader = threading.Thread(target=self._drain, args=(master,), daemon=True)
            self.reader.start()
            return
        self.out_path, self.err_path = tmp / f"{key}.out", tmp / f"{key}.err"
        with self.out_path.open("w") as out, self.err_path.open("w") as err:
            self.proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, env=env)

    def _drain(self, master: int) -> None:
        try:
            while True:
                try:
                    chunk = os.read(master, 65536)
                except OSError:  # the program ended: the terminal hung up
                    return
                if not chunk:
                    return
                self.tty_out += chunk
        finally:
            os.close(master)

    def result(self) -> tuple[int, str, str, Path]:
        if self.reader is not None:
            self.reader.join(timeout=10)
            return self.proc.returncode, self.tty_out.decode(errors="replace"), "", self.log
        return self.proc.returncode, self.out_path.read_text(), self.err_path.read_text(), self.log


#: Signals sent once the weld's log has its first periods (during the traverse).
_SIGNALS = {"sigint": signal.SIGINT, "sigterm": signal.SIGTERM, "kill": signal.SIGKILL}


@pytest.fixture(scope="module")
def runs(tmp_path_factory, fast_exit):
    tmp = tmp_path_factory.mktemp("weld-cli")
    fast = ["--recipe", fast_exit]
    specs = {  # longest first
        "faulted": ["weld", "--duration", "8", "--faults", "delay:robot@4,delay=0.2"],  # the README's example
        "main": ["weld", *fast, "--duration", "6", "--json", "--faults", "tc_open:probe@4+0.25"],
        "shadow": [
            "weld",
            *fast,
            "--scenario",
            "fig29",
            "--duration",
            "6",
            "--json",
            "--shadow",
            "mpc",
            "--switch-to",
            "smith",
            "--switch-at",
            "4",
        ],
        "sigint": ["weld", *fast, "--duration", "20", "--quiet"],
        # on a terminal: the live view; shorter than the settling window (5 s): no metrics
        "tty": ["weld", *fast, "--duration", "3"],
        "sigterm": ["weld", *fast, "--duration", "20", "--json"],
        "kill": ["weld", *fast, "--duration", "20"],
    }
    # at most four welds at once, the next starting as one ends: each runs its own virtual cell, and
    # a 2-core machine shared by seven of them starves their sensor streams (holds and aborts that are
    # load). The terminal weld draws its live view as well: it waits until the MPC shadow weld and the
    # main job have ended.
    after = {"tty": ("main", "shadow")}
    waiting, running, out = list(specs), [], {}
    deadline = time.monotonic() + 240.0
    try:
        while waiting or running:
            assert time.monotonic() < deadline, f"welds still running: {[j.key for j in running]}"
            ready = [k for k in waiting if all(d in out for d in after.get(k, ()))]
            for key in ready[: 4 - len(running)]:
                waiting.remove(key)
                running.append(_Job(key, specs[key], tmp, tty=key == "tty"))
            for job in list(running):
                sig = _SIGNALS.get(job.key)
                if sig and not job.signalled and job.log.exists() and job.log.read_text().count("\n") >= 20:
                    job.proc.send_signal(sig)
                    job.signalled = True
                if job.proc.poll() is not None:
                    running.remove(job)
                    out[job.key] = job.result()
            time.sleep(0.05)
    finally:
        for job in running:
            job.proc.kill()
            job.proc.wait()
    return out


def test_main_job_completes_holds_a_short_fault_and_logs_every_period(runs):
    code, stdout, stderr, log = runs["main"]
    assert code == 0, stderr
    res = json.loads(stdout)
    assert res["status"] == "completed" and res["cell"] == "virtual cell" and res["exit_ok"]
    assert res["metrics"]["limit_violations"] == 0
    assert [s["step"] for s in res["exit_sequence"]] == ["stop_loops", "hold_speed", "retract", "stop_spindle"]
    rows = _rows(log)
    periods = [r for r in rows if r["action"] not in ("exit", "end")]
    # the 0.25 s open thermocouple is held: the longest run of held periods (5, give or take the edges);
    # a loaded machine may add short holds of its own (a late sample), counted in hold_ticks too
    held_runs, run = [], None
    for r in periods:
        if r["action"] != "hold":
            run = None
        elif run is None:
            run = [r]
            held_runs.append(run)
        else:
            run.append(r)
    assert held_runs, "the open thermocouple was not held"
    fault = max(held_runs, key=len)
    # held for the fault's 0.25 s, from the first held period to the resume: 3 to 8 periods of 50 ms,
    # and a period a busy host skipped (C03) counts by its time (allowance: 50 ms of scheduling delay)
    resume = periods[periods.index(fault[-1]) + 1]
    held_s = float(resume["t_s"]) - float(fault[0]["t_s"])
    assert "P06 thermocouple" in fault[0]["event"] and res["hold_ticks"] >= len(fault)
    assert 0.15 - 1e-6 <= held_s <= 0.4 + 0.05, (held_s, [(r["t_s"], r["action"], r["cause"]) for r in fault])
    # every period logged; one a loaded machine made late is skipped and counted (C03), never lost
    assert len(periods) == res["ticks"] and res["ticks"] + res["skipped"] == 120
    assert all(r["ack_ms"] for r in periods[1:])  # every command acknowledged by the (virtual) robot
    assert rows[-1]["action"] == "end" and rows[-1]["event"].startswith("completed")


def test_a_weld_log_is_never_overwritten(runs, capsys):
    _, _, _, log = runs["main"]
    code, _, err = _cli(capsys, "weld", "--duration", "6", "--log", str(log))
    assert code == 2 and "never overwritten" in err and err.count("\n") == 1


def test_readme_fault_example_ends_as_documented(runs):
    code, stdout, stderr, log = runs["faulted"]
    assert code == 1 and "Traceback" not in stderr, stderr
    assert stdout.startswith("weld aborted on the virtual cell")
    assert "reason: R04" in stdout and "exit ok     retract" in stdout and "exit ok     stop_spindle" in stdout
    assert "no metrics" in stdout  # aborted before the settling window: said, not a crash
    assert _rows(log)[-1]["event"].startswith("aborted: R04")


@pytest.mark.parametrize("which", ["sigint", "sigterm"])
def test_a_signal_stops_the_weld_through_the_exit_sequence(runs, which):
    """The loop stops at its next period, the exit sequence runs, exit status 130 (SIGHUP, SIGQUIT and
    a terminal that hangs up: tests/test_weld_exits.py)."""
    code, stdout, stderr, log = runs[which]
    name = which.upper()
    assert code == 130 and "Traceback" not in stderr, (code, stderr)
    if which == "sigterm":  # the --json weld
        res = json.loads(stdout)
        assert res["status"] == "interrupted" and name in res["reason"] and res["exit_ok"]
    else:
        assert stdout.startswith("weld interrupted") and name in stdout
    rows = _rows(log)
    assert [r["event"].split(":")[0] for r in rows if r["action"] == "exit"][-2:] == ["retract", "stop_spindle"]
    assert rows[-1]["event"].startswith(f"interrupted: S02 operator stop ({name})")
    manifest = json.loads(log.with_name(log.stem + ".manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["exit_code"] == 130


def test_a_weld_shorter_than_the_settling_window_says_so(runs):
    code, text, _, _ = runs["tty"]  # stdout and stderr on the terminal
    assert code == 0 and "Traceback" not in text, text
    assert "no metrics" in text and "weld completed" in text


def test_cell_survives_two_quick_signals_with_the_readme_faults():
    """`fswmpc cell` with the README's fault example: SIGINT then SIGTERM at once, clean exit 0."""
    proc = _popen("cell", "--scenario", "recipe", "--faults", "cut:robot@10+1;tc_open:probe@20")
    try:
        for _ in range(4):
            assert proc.stdout.readline().count(": ") == 1
        proc.send_signal(signal.SIGINT)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0 and "Traceback" not in err, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_shadow_mpc_on_a_live_fig29_weld_is_the_offline_mpc_and_the_hand_over_is_bumpless(runs, recipe):
    import numpy as np

    from fswmpc.controllers import make_controller
    from fswmpc.runtime.control import plan_for
    from fswmpc.runtime.replay import read_runtime_rows, replay
    from fswmpc.scenarios import get_scenario

    code, stdout, stderr, log = runs["shadow"]
    assert code == 0, (stdout[-2000:], stderr)
    res = json.loads(stdout)
    assert res["shadow"]["controller"] == "mpc" and res["shadow"]["periods"] == res["ticks"]
    rows = read_runtime_rows(log)
    # shadow: the logged MPC commands are what the MPC computes offline from the logged measurements
    again = replay(make_controller("mpc", recipe), rows, plan_for(get_scenario("fig29", recipe), recipe))
    ok = [i for i, r in enumerate(rows) if r["shadow_status"] != "fallback" and again.status[i] != "fallback"]
    assert len(ok) > 0.9 * len(rows)
    rpm_s = np.array([float(r["rpm_shadow"]) for r in rows])
    z_s = np.array([float(r["z_shadow_mm"]) for r in rows])
    assert np.max(np.abs(again.rpm_cmd[ok] - rpm_s[ok])) < 0.5
    assert np.max(np.abs(again.z_cmd_mm[ok] - z_s[ok])) < 1e-3
    # hand-over at 4 s: logged, bumpless (within one period's rate limit), smith from then on
    k = next(i for i, r in enumerate(rows) if "hand-over integral -> smith" in r["event"])
    assert -1e-6 <= float(rows[k]["t_s"]) - 4.0 < 0.06 + 0.05  # its period, or the next (50 ms scheduling allowance)
    assert {r["controller"] for r in rows[k:]} == {"smith"}
    L, Ts = recipe.limits, recipe.control_period_s
    for a, b in ((k - 1, k), (k, k + 1)):
        assert abs(float(rows[b]["rpm_cmd"]) - float(rows[a]["rpm_cmd"])) <= L.rpm_rate * Ts + 1e-3
        assert abs(float(rows[b]["z_cmd_mm"]) - float(rows[a]["z_cmd_mm"])) <= L.z_rate * Ts + 1e-5


def test_report_gives_the_welds_own_metrics(runs, tmp_path, capsys, recipe):
    import numpy as np

    code, stdout, _, log = runs["main"]
    weld = json.loads(stdout)
    rc, out, err = _cli(capsys, "report", str(log), "--json", "--plot", str(tmp_path / "r.png"))
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["ended"].startswith("completed") and rep["periods"] == weld["ticks"]
    assert rep["held"] == weld["hold_ticks"]
    assert [e["event"].split()[0] for e in rep["events"]][:2] == ["start", "P06"]
    for k in ("iae_T", "iae_F", "max_abs_err_T", "max_abs_err_F"):
        assert rep["metrics"][k] == pytest.approx(weld["metrics"][k], rel=0.01)
    # the jitter is the log's own (how late the host ran the loop is its business, not this test's)
    t = np.array([float(r["t_s"]) for r in _rows(log) if r["action"] not in ("exit", "end")])
    jitter = np.abs(np.diff(t) - recipe.control_period_s) * 1e3
    assert rep["jitter_ms"]["p50"] == pytest.approx(float(np.percentile(jitter, 50)), abs=1e-6)
    assert rep["jitter_ms"]["max"] == pytest.approx(float(jitter.max()), abs=1e-6)
    assert (tmp_path / "r.png").stat().st_size > 10_000
    assert rep["manifest"]["versions"]["fswmpc"] and rep["manifest"]["exit_code"] == 0


def test_report_reads_a_log_killed_mid_weld_up_to_its_last_period(runs, capsys):
    code, _, _, log = runs["kill"]
    assert code == -signal.SIGKILL
    whole = [line for line in log.read_text().splitlines(keepends=True) if line.endswith("\n")]
    rc, out, err = _cli(capsys, "report", str(log), "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["ended"].startswith("no end row")
    assert rep["periods"] == len(whole) - 1 >= 10  # every whole period row but the header
    assert rep["manifest"]["status"] is None  # the manifest of a weld that never ended says so


def test_simulate_like_reruns_a_weld_with_its_settings(runs, capsys):
    _, stdout, _, log = runs["main"]
    code, out, err = _cli(capsys, "simulate", "--like", str(log), "--json")
    assert code == 0, err
    sim = json.loads(out)
    assert sim["controller"] == "integral" and sim["scenario"] == "recipe"
    assert sim["metrics"]["limit_violations"] == 0


def test_live_view_renders_the_period_without_drawing_in_the_loop():
    import io

    from rich.console import Console

    from fswmpc.runtime.live import LiveView

    buf = io.StringIO()
    view = LiveView("fswmpc weld: integral on fig29", 40.0, 0.05, Console(file=buf, width=100, force_terminal=False))
    row = {
        "t_s": 12.5,
        "T_degC": 551.2,
        "T_ref_degC": 550.0,
        "F_N": 4012.0,
        "F_ref_N": 4000.0,
        "rpm_applied": 2001.0,
        "rpm_cmd": 2003.0,
        "z_applied_mm": 10.5,
        "z_cmd_mm": 10.51,
        "rpm_shadow": float("nan"),
        "state": "holding",
        "phase": "TRAVERSE",
        "controller": "integral",
        "action": "hold",
        "event": "P06 thermocouple unusable",
    }
    view.update(row)  # only stores
    assert buf.getvalue() == ""
    view.console.print(view.render())
    text = buf.getvalue()
    for piece in ("T [degC]", "551.2", "4012", "2003", "10.510", "holding", "TRAVERSE", "12.50 s  P06 thermocouple"):
        assert piece in text, piece


def test_live_view_is_on_a_terminal_and_off_with_json(runs):
    code, text, _, log = runs["tty"]  # on a real pseudo-terminal
    assert code == 0, _rows(log)[-1]["event"]
    assert "supervisor" in text and "last event" in text and "weld completed" in text
    code, quiet_out, _, _ = runs["sigint"]  # --quiet, output to a file
    assert code == 130 and "last event" not in quiet_out and quiet_out.startswith("weld interrupted")


def test_a_cell_that_cannot_be_opened_is_one_line_and_no_weld(tmp_path, capsys):
    """The shipped cell file points at ports that do not exist here: nothing moves, one line, exit 2."""
    from fswmpc.drivers.config import default_cell_path

    log = tmp_path / "w.csv"
    code, _, err = _cli(capsys, "weld", "--config", str(default_cell_path()), "--log", str(log))
    assert code == 2 and err.count("\n") == 1 and "weld not started" in err, err
    manifest = json.loads((tmp_path / "w.manifest.json").read_text())
    assert manifest["status"] == "not started"
