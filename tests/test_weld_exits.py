"""How ``fswmpc weld`` ends when what surrounds it fails: its exit status and its record on every path.

Real programs (``python -m fswmpc weld``) against their own virtual cells: SIGHUP and SIGQUIT
mid-weld, stdout a pipe closed before the weld ends or the full device /dev/full, the terminal
hanging up under the live view (a real pseudo-terminal as the controlling terminal, closed
mid-weld: the kernel's SIGHUP and EIO), a log that cannot grow (a real file-size limit, EFBIG), a
real full disk (a small tmpfs in a user and mount namespace, filled by another program mid-weld;
skipped where such namespaces are not allowed), and a robot link cut that makes the exit sequence
fail. A module fixture runs the welds two at a time with the fastest exit the paper's recipe
allows, each weld once (its virtual cell runs in its own process, so a loaded machine no longer
fails the start-up check). Which signals become a stop is checked in a child process that sends itself each of them.
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import resource
import select
import shutil
import signal
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FAST_EXIT = {
    "retract_rate_mm_s = 5.0": "retract_rate_mm_s = 50.0",
    "spindle_stop_rate_rpm_s = 1000.0": "spindle_stop_rate_rpm_s = 20000.0",
}
ABORT = ["--duration", "6", "--faults", "trip:spindle@4"]  # the spindle drive trips 2 s into the traverse


@pytest.fixture(scope="module")
def fast_exit(tmp_path_factory) -> str:
    from fswmpc.recipe import recipe_text

    text = recipe_text()
    for old, new in FAST_EXIT.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("recipe") / "fast-exit.toml"
    path.write_text(text)
    return str(path)


def _plain_signals() -> None:
    """In a weld's child: the signal dispositions a weld started from a terminal has. A test run
    under ``nohup`` or as a background job inherits SIGHUP / SIGINT / SIGQUIT ignored, and the
    weld rightly leaves an ignored signal ignored; these tests are about a plain start."""
    for sig in (signal.SIGHUP, signal.SIGINT, signal.SIGQUIT):
        signal.signal(sig, signal.SIG_DFL)


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return {**env, "PYTHONPATH": str(ROOT), **extra}


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _manifest(log: Path) -> dict | None:
    path = log.with_name(log.stem + ".manifest.json")
    return json.loads(path.read_text()) if path.exists() else None


def _lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


class _Weld:
    """``fswmpc weld ARGS --log DIR/w.csv`` with stdout to a file, a pipe closed at once, or /dev/full."""

    def __init__(self, key: str, args: list[str], tmp: Path, stdout: str = "file", env=None, limit_bytes=None):
        self.key, self.args, self.stdout_kind = key, args, stdout
        self.tmp, self.attempt = tmp, 0
        self.env = env or _env()
        self.limit_bytes = limit_bytes
        self._new_dir()

    def _new_dir(self) -> None:
        self.attempt += 1
        self.dir = self.tmp / f"{self.key}-{self.attempt}"
        self.dir.mkdir()
        self.log = self.dir / "w.csv"

    def _preexec(self):
        if self.limit_bytes is None:
            return _plain_signals

        def limit() -> None:  # a real file-size limit for every file the weld writes (EFBIG past it)
            _plain_signals()
            resource.setrlimit(resource.RLIMIT_FSIZE, (self.limit_bytes, self.limit_bytes))

        return limit

    def start(self) -> None:
        cmd = [sys.executable, "-m", "fswmpc", "weld", *self.args, "--log", str(self.log)]
        self.out_path, self.err_path = self.dir.with_suffix(".out"), self.dir.with_suffix(".err")
        with self.err_path.open("w") as err:
            if self.stdout_kind == "closed pipe":
                self.proc = subprocess.Popen(
                    cmd, stdout=subprocess.PIPE, stderr=err, env=self.env, preexec_fn=self._preexec()
                )
                self.proc.stdout.close()  # the reader is gone before a byte is written (`| head -c 0`)
            else:
                where = "/dev/full" if self.stdout_kind == "/dev/full" else self.out_path
                with open(where, "w") as out:
                    self.proc = subprocess.Popen(cmd, stdout=out, stderr=err, env=self.env, preexec_fn=self._preexec())

    def tick(self) -> None:
        pass

    def done(self) -> bool:
        return self.proc.poll() is not None

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()

    def result(self) -> dict:
        out = self.out_path.read_text() if self.out_path.exists() else ""
        return {
            "rc": self.proc.returncode,
            "stdout": out,
            "stderr": self.err_path.read_text(),
            "log": self.log,
            "manifest": _manifest(self.log),
            "files": sorted(p.name for p in self.dir.iterdir()),
            "attempts": self.attempt,
        }


class _Signalled(_Weld):
    """Sent ``sig`` once the log has its first periods (during the traverse)."""

    def __init__(self, key: str, args: list[str], tmp: Path, sig: signal.Signals):
        super().__init__(key, args, tmp)
        self.sig = sig

    def start(self) -> None:
        self.signalled = False
        super().start()

    def tick(self) -> None:
        if not self.signalled and _lines(self.log) >= 20:
            self.proc.send_signal(self.sig)
            self.signalled = True


class _HangUp(_Weld):
    """The weld on a pseudo-terminal that is its controlling terminal (live view on), closed once the
    log has its first periods: the kernel sends SIGHUP, and every later write to the terminal fails."""

    def start(self) -> None:
        self.master, slave = os.openpty()

        def own_terminal() -> None:
            _plain_signals()
            os.setsid()
            fcntl.ioctl(0, termios.TIOCSCTTY, 0)

        cmd = [sys.executable, "-m", "fswmpc", "weld", *self.args, "--log", str(self.log)]
        env = {**self.env, "COLUMNS": "120", "TERM": "xterm"}
        self.proc = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, env=env, preexec_fn=own_terminal)
        os.close(slave)
        self.hang_up = threading.Event()
        self.screen = bytearray()
        self.reader = threading.Thread(target=self._drain, daemon=True)
        self.reader.start()

    def _drain(self) -> None:
        try:
            while not self.hang_up.is_set():
                if select.select([self.master], [], [], 0.05)[0]:
                    try:
                        chunk = os.read(self.master, 65536)
                    except OSError:
                        return
                    if not chunk:
                        return
                    self.screen += chunk
        finally:
            os.close(self.master)  # the terminal goes away

    def tick(self) -> None:
        if not self.hang_up.is_set() and _lines(self.log) >= 20:
            self.hang_up.set()

    def result(self) -> dict:
        self.reader.join(timeout=10)
        return {
            "rc": self.proc.returncode,
            "screen": self.screen.decode(errors="replace"),
            "log": self.log,
            "manifest": _manifest(self.log),
        }


#: Run in a new user and mount namespace: a 1 MiB tmpfs for the log, the weld started, the disk filled
#: by this program once the log has its first periods, then what the weld left copied out.
_DISK_FULL = r"""
import json, os, shutil, subprocess, sys, time
mnt, out = sys.argv[1], sys.argv[2]
if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", mnt], capture_output=True).returncode:
    sys.exit(77)
log = os.path.join(mnt, "w.csv")
cmd = [sys.executable, "-m", "fswmpc", "weld", *sys.argv[3:], "--log", log]
with open(os.path.join(out, "stdout"), "w") as so, open(os.path.join(out, "stderr"), "w") as se:
    proc = subprocess.Popen(cmd, stdout=so, stderr=se)
    while proc.poll() is None and not (os.path.exists(log) and open(log).read().count("\n") >= 20):
        time.sleep(0.05)
    with open(os.path.join(mnt, "filler"), "wb") as fh:
        try:
            while True:
                fh.write(bytes(65536))
                fh.flush()
        except OSError:
            pass
    rc = proc.wait(timeout=120)
names = sorted(os.listdir(mnt))
for name in names:
    if name != "filler":
        shutil.copy(os.path.join(mnt, name), out)
json.dump({"rc": rc, "files": names}, open(os.path.join(out, "result.json"), "w"))
"""


class _DiskFull(_Weld):
    def start(self) -> None:
        script = self.tmp / "disk_full.py"
        script.write_text(_DISK_FULL)
        self.mnt, self.out = self.tmp / f"disk-{self.attempt}", self.dir
        self.mnt.mkdir()
        cmd = ["unshare", "--user", "--map-root-user", "--mount", sys.executable, str(script)]
        self.proc = subprocess.Popen(
            [*cmd, str(self.mnt), str(self.out), *self.args], env=self.env, stderr=subprocess.PIPE, text=True
        )

    def result(self) -> dict:
        err = self.proc.stderr.read()
        if self.proc.returncode != 0:
            return {"skip": f"no tmpfs in a user namespace here (exit {self.proc.returncode}: {err.strip()[:200]})"}
        res = json.loads((self.out / "result.json").read_text())
        log = self.out / "w.csv"
        return {
            **res,
            "stdout": (self.out / "stdout").read_text(),
            "stderr": (self.out / "stderr").read_text(),
            "log": log,
            "log_name": str(self.mnt / "w.csv"),
            "manifest": _manifest(log),
        }


@pytest.fixture(scope="module")
def welds(tmp_path_factory, fast_exit):
    tmp = tmp_path_factory.mktemp("weld-exits")
    fast = ["--recipe", fast_exit]
    jobs = [
        _Weld("exit_failed", ["--duration", "4", *fast, "--faults", "cut:robot@3.5+30", "--quiet"], tmp),
        _HangUp("hangup", ["--duration", "20", *fast], tmp),
        _Signalled("sighup", ["--duration", "20", *fast, "--quiet"], tmp, signal.SIGHUP),
        _Signalled("sigquit", ["--duration", "20", *fast, "--json"], tmp, signal.SIGQUIT),
        _Weld("pipe_buffered", [*ABORT, *fast, "--json"], tmp, stdout="closed pipe"),
        _Weld("pipe_unbuffered", [*ABORT, *fast, "--json"], tmp, stdout="closed pipe", env=_env(PYTHONUNBUFFERED="1")),
        _Weld("dev_full", [*ABORT, *fast], tmp, stdout="/dev/full"),
        _Weld("file_limit", ["--duration", "6", *fast], tmp, limit_bytes=12_000),
    ]
    if shutil.which("unshare"):
        jobs.append(_DiskFull("disk_full", ["--duration", "6", *fast], tmp))
    waiting, running, out = list(jobs), [], {}
    deadline = time.monotonic() + 240.0
    try:
        while waiting or running:
            assert time.monotonic() < deadline, f"welds still running: {[j.key for j in running]}"
            while waiting and len(running) < 2:
                job = waiting.pop(0)
                job.start()
                running.append(job)
            for job in list(running):
                job.tick()
                if job.done():  # once: each weld's virtual cell runs in its own process, none is retried
                    running.remove(job)
                    out[job.key] = job.result()
            time.sleep(0.05)
    finally:
        for job in running:
            job.kill()
    return out


def _assert_exit_rows(log: Path, ended: str) -> list[dict]:
    rows = _rows(log)
    assert [r["event"].split(":")[0] for r in rows if r["action"] == "exit"][-2:] == ["retract", "stop_spindle"]
    assert {r["status"] for r in rows if r["action"] == "exit"} == {"ok"}
    assert rows[-1]["action"] == "end" and rows[-1]["event"].startswith(ended), rows[-1]["event"]
    return rows


@pytest.mark.parametrize("buffering", ["buffered", "unbuffered"])
def test_a_closed_output_pipe_keeps_the_aborts_exit_status(welds, buffering):
    """`fswmpc weld --json | head -c 0`, stdout block-buffered (a pipe's default) or not: the weld
    aborts on the tripped drive and exits 1, not 0 (the broken pipe) nor 120 (the interpreter's own
    failed flush at exit)."""
    w = welds[f"pipe_{buffering}"]
    assert w["rc"] == 1 and "Traceback" not in w["stderr"], w["stderr"]
    _assert_exit_rows(w["log"], "aborted: ")  # D01, the tripped drive (or an earlier abort of a loaded machine)
    assert w["manifest"]["status"] == "aborted" and w["manifest"]["exit_code"] == 1
    assert w["files"] == ["w.csv", "w.manifest.json"]


def test_stdout_on_a_full_device_keeps_the_exit_status_and_says_where_the_result_is(welds):
    w = welds["dev_full"]
    assert w["rc"] == 1 and "Traceback" not in w["stderr"], w["stderr"]
    assert "the summary could not be written to stdout (No space left on device); see the log" in w["stderr"]
    _assert_exit_rows(w["log"], "aborted: ")
    assert w["manifest"]["exit_code"] == 1


def test_a_weld_whose_exit_sequence_failed_exits_4_and_says_so(welds):
    """The robot link is cut for good mid-weld: the weld aborts, the host cannot confirm its exit
    steps, and the status is 4 (exit sequence failed), which no other ending has."""
    w = welds["exit_failed"]
    assert w["rc"] == 4 and "Traceback" not in w["stderr"], w["stderr"]
    assert "weld aborted on the virtual cell" in w["stdout"] and "exit FAILED" in w["stdout"]
    assert "THE EXIT SEQUENCE FAILED" in w["stdout"]
    rows = _rows(w["log"])
    assert rows[-1]["action"] == "end" and rows[-1]["status"] == "exit failed"
    assert w["manifest"]["status"] == "aborted" and w["manifest"]["exit_code"] == 4


def test_a_log_that_cannot_grow_stops_the_weld_which_still_reports_its_end(welds):
    """A real file-size limit (12 kB) stops the log mid-weld (EFBIG): the weld aborts by S04 through
    its exit sequence, prints its status, reason and exit steps, exits 1, and its manifest (a file
    that can still be written) is finished; the log ends on a whole row; no temporary file is left."""
    w = welds["file_limit"]
    assert w["rc"] == 1 and "Traceback" not in w["stderr"], (w["stdout"], w["stderr"])
    out = w["stdout"]
    assert out.startswith("weld aborted on the virtual cell")
    assert f"reason: S04 weld log {w['log']}: File too large" in out
    assert "exit ok     retract" in out and "exit ok     stop_spindle" in out
    assert "not recorded: not every row reached the log" in out
    m = w["manifest"]
    assert m["status"] == "aborted" and m["exit_code"] == 1 and m["reason"].startswith("S04 weld log")
    assert m["log_error"].endswith("File too large")
    assert w["files"] == ["w.csv", "w.manifest.json"]  # no .tmp beside them
    assert w["log"].read_bytes().endswith(b"\n") and len(_rows(w["log"])) >= 20


def test_a_full_disk_mid_weld_keeps_the_result_in_the_log_the_manifest_and_the_status(welds):
    """A real full file system: the log's first failed write gives back the space the log held in
    reserve, so the exit sequence's rows, the end row and the finished manifest are still written."""
    w = welds.get("disk_full") or {"skip": "no unshare here"}
    if "skip" in w:
        pytest.skip(w["skip"])
    assert w["rc"] == 1 and "Traceback" not in w["stderr"], (w["stdout"], w["stderr"])
    assert f"reason: S04 weld log {w['log_name']}: No space left on device" in w["stdout"]
    assert "exit ok     retract" in w["stdout"] and "exit ok     stop_spindle" in w["stdout"]
    _assert_exit_rows(w["log"], "aborted: S04 weld log")
    m = w["manifest"]
    assert m["status"] == "aborted" and m["exit_code"] == 1 and "No space left" in m["log_error"]
    assert w["files"] == ["filler", "w.csv", "w.manifest.json"]  # no .tmp left


def test_a_terminal_that_hangs_up_stops_the_weld_through_the_exit_sequence(welds):
    """Closing the operator's terminal mid-weld (SIGHUP, then EIO on every write to it) is an operator
    stop: the exit sequence runs, the log and the manifest say how the weld ended, exit status 130."""
    w = welds["hangup"]
    assert "supervisor" in w["screen"]  # the live view was on
    assert w["rc"] == 130, (w["rc"], w["screen"][-2000:])
    _assert_exit_rows(w["log"], "interrupted: S02 operator stop (SIGHUP)")
    assert w["manifest"]["status"] == "interrupted" and w["manifest"]["exit_code"] == 130


@pytest.mark.parametrize("which", ["sighup", "sigquit"])
def test_sighup_and_sigquit_stop_the_weld_through_the_exit_sequence(welds, which):
    """Their default would end the process with no exit sequence: they are operator stops as SIGINT
    and SIGTERM are (rule S02), the loop stops at its next period, exit status 130."""
    w, name = welds[which], which.upper()
    assert w["rc"] == 130 and "Traceback" not in w["stderr"], (w["rc"], w["stderr"])
    if which == "sigquit":  # the --json weld
        res = json.loads(w["stdout"])
        assert res["status"] == "interrupted" and name in res["reason"] and res["exit_ok"] and res["exit_code"] == 130
    else:
        assert w["stdout"].startswith("weld interrupted") and f"S02 operator stop ({name})" in w["stdout"]
    _assert_exit_rows(w["log"], f"interrupted: S02 operator stop ({name})")
    assert w["manifest"]["status"] == "interrupted" and w["manifest"]["exit_code"] == 130


def test_a_manifest_that_cannot_be_written_starts_no_weld_and_leaves_no_file(tmp_path):
    """The run manifest cannot be written (a 4 kB file-size limit, EFBIG): no weld starts, one line
    says why, exit 2, and neither a temporary manifest nor an empty log is left behind."""
    log = tmp_path / "w.csv"

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4000, 4000))

    proc = subprocess.run(
        [sys.executable, "-m", "fswmpc", "weld", "--duration", "3", "--log", str(log)],
        capture_output=True,
        text=True,
        env=_env(),
        preexec_fn=limit,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "weld not started: cannot write the run manifest" in proc.stderr and "File too large" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


#: Every signal whose default ends a process and that can be caught, the real-time ones too.
ENDING = ["SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2", "SIGALRM", "SIGVTALRM", "SIGPROF"]
ENDING += ["SIGXCPU", "SIGIO", "SIGPWR", "SIGSTKFLT"]

_SEND_EACH = r"""
import os, signal, sys
from fswmpc.cellio import StopRequest
from fswmpc.runtime.procedure import operator_signals

names = sys.argv[2:]
nums = [getattr(signal, n) for n in names if hasattr(signal, n)]
nums += list(range(signal.SIGRTMIN, signal.SIGRTMAX + 1))
for s in (signal.SIGHUP, signal.SIGINT, signal.SIGQUIT):  # a plain start (the test run may be under nohup)
    signal.signal(s, signal.SIG_DFL)
if sys.argv[1] == "nohup":  # started as nohup and a background job of a script start it
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGUSR1, lambda *a: print("the program's own SIGUSR1 handler", flush=True))
for s in nums:
    stop = StopRequest()
    with operator_signals(stop):
        os.kill(os.getpid(), s)
        for _ in range(3):  # the handler runs between bytecodes, right after the signal
            pass
    print(int(s), stop.reason or "-", flush=True)
"""


@pytest.mark.parametrize("start", ["plain", "nohup"])
def test_every_signal_that_would_end_the_weld_becomes_a_stop_request(start):
    """Sent to a process inside :func:`operator_signals`: each signal that would end it (SIGHUP, SIGQUIT,
    SIGUSR1, ... the real-time ones) is a stop request named after it, as SIGINT and SIGTERM are. A
    signal the program was started with ignored (nohup's SIGHUP) or that it handles itself stays so;
    SIGINT and SIGTERM are caught whatever."""
    proc = subprocess.run(
        [sys.executable, "-c", _SEND_EACH, start, *ENDING], capture_output=True, text=True, env=_env(), timeout=60
    )
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-500:], proc.stderr[-2000:])
    got = dict(line.split(" ", 1) for line in proc.stdout.splitlines() if line[0].isdigit())
    expected = {}
    for name in ENDING:
        if hasattr(signal, name):
            expected[str(int(getattr(signal, name)))] = f"operator stop ({name})"
    for n in range(signal.SIGRTMIN, signal.SIGRTMAX + 1):
        named = {signal.SIGRTMIN: "SIGRTMIN", signal.SIGRTMAX: "SIGRTMAX"}.get(n)
        expected[str(n)] = f"operator stop ({named})" if named else None
    if start == "nohup":
        expected[str(int(signal.SIGHUP))] = "-"  # still ignored: the weld goes on when the terminal closes
        expected[str(int(signal.SIGUSR1))] = "-"
        assert "the program's own SIGUSR1 handler" in proc.stdout
    for num, reason in expected.items():
        if reason is None:  # a real-time signal: named from SIGRTMIN
            assert got[num] == f"operator stop (SIGRTMIN+{int(num) - signal.SIGRTMIN})", (num, got[num])
        else:
            assert got[num] == reason, (num, got[num])


def test_the_exit_codes_are_the_welds_and_documented_in_the_help_and_the_readme(capsys):
    """One table (fswmpc.commands.weld.EXIT_CODES): the codes WeldResult gives, in `weld --help` and
    in the README's table."""
    from fswmpc.cli import main
    from fswmpc.commands.weld import EXIT_CODES
    from fswmpc.runtime.run import EXIT_SEQUENCE_FAILED, EXIT_STATUS

    codes = {code for code, _ in EXIT_CODES}
    assert codes == {*EXIT_STATUS.values(), EXIT_SEQUENCE_FAILED, 2}
    with pytest.raises(SystemExit):
        main(["weld", "--help"])
    shown = capsys.readouterr().out
    readme = (ROOT / "README.md").read_text()
    for code, text in EXIT_CODES:
        assert f"  {code:<4} {text}" in shown
        assert f"\n| {code} | " in readme, code
