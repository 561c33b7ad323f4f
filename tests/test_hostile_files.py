"""Hostile files given to the commands that read logs and manifests: ``report``, ``learn``,
``identify`` and ``simulate --like``.

Each hostile file (a byte-order mark, a 300 kB cell, an unterminated quote, garbage cells, a log
of one column, an empty log, ``/dev/zero``, a FIFO, a directory; a manifest without a recipe, a
JSON list, an unknown scenario, broken JSON, a broken recipe text, a duration that is no number, a
FIFO or ``/dev/zero`` as the manifest) must end the command within a second with exit status 2 and
one line on stderr that names the file and what is wrong, never a traceback or a hang. The
commands run in-process (:func:`fswmpc.cli.main`, in a thread so that a hang is caught and
undone), the FIFO and ``/dev/zero`` also as real programs. The readers themselves are fuzzed:
any bytes read as a log, or any JSON as a manifest, give the log or the one clear error.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fswmpc.cli import main
from fswmpc.logformat import LogFormatError, read_log, read_run_manifest, read_weld_log
from fswmpc.recipe import default_recipe_path, load_recipe
from fswmpc.runtime.manifest import manifest_path
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import ConfigError
from tests.weld_logs import virtual_weld

ROOT = Path(__file__).resolve().parents[1]
#: A program (its own process) that has not ended after this long hangs [s]: at once is well under
#: a second on a quiet host, and a loaded one (two CPU-bound processes beside the suite) took over 10 s
PROGRAM_HANG_S = 60
PAPER = str(default_recipe_path())
#: Longest a command may take on a hostile file [s] (in-process: the imports are done).
WITHIN_S = 1.0
#: A command still running after this long hangs [s].
HANG_S = 5.0


@pytest.fixture(scope="module")
def weld(tmp_path_factory) -> Path:
    """A completed 8 s fig29 weld (log and manifest), made in virtual time; each command has run
    once (on a log that does not exist), so that the time a hostile file takes is not the imports'."""
    tmp = tmp_path_factory.mktemp("weld")
    path = tmp / "weld.csv"
    assert virtual_weld(path, load_recipe(), SCENARIOS["fig29"], 8.0) == "completed"
    with contextlib.redirect_stderr(io.StringIO()):
        for command in ("report", "learn", "identify", "like"):
            assert main(_argv(command, tmp / "none.csv", tmp)) == 2
    return path


# ----------------------------------------------------------------------------- hostile files


def _copy(weld: Path, tmp: Path, name: str, text: str | bytes | None = None, manifest=None) -> Path:
    """``weld`` as ``tmp/name`` (its text replaced by ``text``), with its manifest (or ``manifest``)."""
    path = tmp / name
    data = weld.read_bytes() if text is None else text
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    m = manifest_path(path)
    if manifest is None:
        m.write_bytes(manifest_path(weld).read_bytes())
    elif isinstance(manifest, str):
        m.write_text(manifest)
    else:
        m.write_text(json.dumps(manifest))
    return path


def _lines(weld: Path) -> list[str]:
    return weld.read_text().splitlines(keepends=True)


def _cell(line: str, column: int, value: str) -> str:
    cells = line.rstrip("\n").split(",")
    cells[column] = value
    return ",".join(cells) + "\n"


def bom(weld, tmp):
    return _copy(weld, tmp, "bom.csv", b"\xef\xbb\xbf" + weld.read_bytes())


def field_300k(weld, tmp):
    lines = _lines(weld)
    lines[30] = _cell(lines[30], -1, '"' + "x" * 300_000 + '"')  # the event column
    return _copy(weld, tmp, "field.csv", "".join(lines))


def unterminated_quote(weld, tmp):
    lines = _lines(weld)
    lines[20] = '"' + lines[20]
    return _copy(weld, tmp, "quote.csv", "".join(lines))


def garbage_cells(weld, tmp):
    lines = _lines(weld)
    lines[30] = _cell(_cell(lines[30], 0, "zz.5"), 5, "4e3\u00b5")  # t_s and F_N of line 31
    return _copy(weld, tmp, "garbage.csv", "".join(lines))


def action_only(weld, tmp):
    return _copy(weld, tmp, "action.csv", "action\n" + "continue\n" * 30 + "end\n")


def empty(weld, tmp):
    return _copy(weld, tmp, "empty.csv", "")


def dev_zero(weld, tmp):
    path = tmp / "zero.csv"
    path.symlink_to("/dev/zero")
    manifest_path(path).write_bytes(manifest_path(weld).read_bytes())
    return path


def fifo(weld, tmp):
    path = tmp / "fifo.csv"
    os.mkfifo(path)
    manifest_path(path).write_bytes(manifest_path(weld).read_bytes())
    return path


def directory(weld, tmp):
    path = tmp / "dir.csv"
    path.mkdir()
    return path


def _manifest(weld: Path) -> dict:
    return json.loads(manifest_path(weld).read_text())


def manifest_without_recipe(weld, tmp):
    return _copy(weld, tmp, "norecipe.csv", manifest={k: v for k, v in _manifest(weld).items() if k != "recipe"})


def manifest_list(weld, tmp):
    return _copy(weld, tmp, "list.csv", manifest=json.dumps([_manifest(weld)]))


def manifest_unknown_scenario(weld, tmp):
    return _copy(weld, tmp, "scenario.csv", manifest={**_manifest(weld), "scenario": "fig99"})


def manifest_broken_json(weld, tmp):
    return _copy(weld, tmp, "json.csv", manifest=manifest_path(weld).read_text()[:-40])


def manifest_broken_recipe(weld, tmp):
    m = _manifest(weld)
    m["recipe"]["text"] = m["recipe"]["text"].replace("[model]", "[model", 1)
    return _copy(weld, tmp, "toml.csv", manifest=m)


def manifest_duration_text(weld, tmp):
    return _copy(weld, tmp, "duration.csv", manifest={**_manifest(weld), "duration_s": "eight"})


def manifest_fifo(weld, tmp):
    path = _copy(weld, tmp, "mfifo.csv")
    manifest_path(path).unlink()
    os.mkfifo(manifest_path(path))
    return path


def manifest_dev_zero(weld, tmp):
    path = _copy(weld, tmp, "mzero.csv")
    manifest_path(path).unlink()
    manifest_path(path).symlink_to("/dev/zero")
    return path


LOG = "log"  # the message names the log
MANIFEST = "manifest"  # the message names the manifest beside it
#: name, how the file is made, which file the message names, words it must hold
LOG_CASES = [
    ("field_300k", field_300k, LOG, ["line 31", "CSV field limit"]),
    ("unterminated_quote", unterminated_quote, LOG, ["line 21", "quote", "never closes"]),
    ("garbage_cells", garbage_cells, LOG, ["line 31, column t_s", "'zz.5' is not a"]),
    ("action_only", action_only, LOG, ["missing column", "t_s", "found: action"]),
    ("empty", empty, LOG, ["empty file"]),
    ("dev_zero", dev_zero, LOG, ["is a character device, not a regular file"]),
    ("fifo", fifo, LOG, ["is a FIFO (named pipe), not a regular file"]),
    ("directory", directory, LOG, ["is a directory"]),
]
MANIFEST_CASES = [
    ("manifest_without_recipe", manifest_without_recipe, MANIFEST, ["no recipe", "fswmpc weld"]),
    ("manifest_list", manifest_list, MANIFEST, ["a JSON list, not an object"]),
    ("manifest_unknown_scenario", manifest_unknown_scenario, MANIFEST, ["unknown scenario 'fig99'", "fig29"]),
    ("manifest_broken_json", manifest_broken_json, MANIFEST, ["not valid JSON", "line"]),
    ("manifest_broken_recipe", manifest_broken_recipe, MANIFEST, ["recipe text", "TOML"]),
    ("manifest_duration_text", manifest_duration_text, MANIFEST, ["duration_s", "'eight'", "not a number"]),
    ("manifest_fifo", manifest_fifo, MANIFEST, ["is a FIFO (named pipe), not a regular file"]),
    ("manifest_dev_zero", manifest_dev_zero, MANIFEST, ["is a character device, not a regular file"]),
]


def _argv(command: str, path: Path, tmp: Path) -> list[str]:
    return {
        "report": ["report", str(path)],
        "learn": ["learn", str(path), "--recipe", PAPER, "--out", str(tmp / "learned.toml")],
        "identify": ["identify", str(path)],
        "like": ["simulate", "--like", str(path), "--json"],
    }[command]


def _unblock(path: Path) -> None:
    """Let a reader blocked on the FIFO ``path`` (or the manifest FIFO beside it) go: open its write end."""
    for p in (path, manifest_path(path)):
        if p.exists() and not p.is_file() and not p.is_dir() and p.is_fifo():
            try:
                os.close(os.open(p, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                pass


def _run(capsys, argv: list[str], path: Path) -> tuple[int, str, str, float]:
    """``fswmpc ARGV`` in-process, in a thread: (status, stdout, stderr, seconds); fails on a hang."""
    result: dict = {}

    def target() -> None:
        t0 = time.perf_counter()
        try:
            result["code"] = main(argv)
        except SystemExit as exc:
            result["code"] = exc.code
        except BaseException as exc:  # a traceback: reported below
            result["exc"] = exc
        result["s"] = time.perf_counter() - t0

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(HANG_S)
    if thread.is_alive():
        _unblock(path)
        thread.join(HANG_S)
        capsys.readouterr()
        pytest.fail(f"fswmpc {' '.join(argv)} hangs (still running after {HANG_S:g} s)")
    out, err = capsys.readouterr()
    if "exc" in result:
        raise result["exc"]
    return result["code"], out, err, result["s"]


def _assert_one_line(code, out, err, seconds, named: Path, words, argv) -> None:
    what = f"fswmpc {' '.join(argv)}"
    assert code == 2, f"{what}: exit {code}, stderr {err!r}"
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fswmpc: error: "), f"{what}: {err!r}"
    assert "Traceback" not in err and str(named) in lines[0], f"{what}: {lines[0]!r} does not name {named}"
    for w in words:
        assert w in lines[0], f"{what}: {w!r} not in {lines[0]!r}"
    assert seconds < WITHIN_S, f"{what}: took {seconds:.2f} s"


@pytest.mark.parametrize("command", ["report", "learn", "identify"])
@pytest.mark.parametrize(("name", "make", "names", "words"), LOG_CASES, ids=[c[0] for c in LOG_CASES])
def test_a_hostile_log_is_one_line_exit_2_within_a_second(capsys, tmp_path, weld, command, name, make, names, words):
    path = make(weld, tmp_path)
    argv = _argv(command, path, tmp_path)
    code, out, err, seconds = _run(capsys, argv, path)
    _assert_one_line(code, out, err, seconds, path, words, argv)
    assert not (tmp_path / "learned.toml").exists()


@pytest.mark.parametrize("command", ["report", "learn", "like"])
@pytest.mark.parametrize(("name", "make", "names", "words"), MANIFEST_CASES, ids=[c[0] for c in MANIFEST_CASES])
def test_a_hostile_manifest_is_one_line_exit_2_within_a_second(
    capsys, tmp_path, weld, command, name, make, names, words
):
    path = make(weld, tmp_path)
    argv = _argv(command, path, tmp_path)
    code, out, err, seconds = _run(capsys, argv, path)
    _assert_one_line(code, out, err, seconds, manifest_path(path), words, argv)
    assert not (tmp_path / "learned.toml").exists()


def test_what_a_weld_log_may_hold_reads_as_without(capsys, tmp_path, weld):
    """A byte-order mark (a spreadsheet's UTF-8 export) is no part of the header, and an event may
    quote a message over two lines: the log reports and learns as it would without them."""
    path = bom(weld, tmp_path)
    lines = path.read_bytes().decode("utf-8").splitlines(keepends=True)
    lines[40] = _cell(lines[40], -1, '"P06 force sensor unusable\n(stale)"')
    path.write_text("".join(lines), encoding="utf-8")
    code, out, err, _ = _run(capsys, ["report", str(weld), "--json"], weld)
    assert code == 0, err
    plain = json.loads(out)
    code, out, err, _ = _run(capsys, ["report", str(path), "--json"], path)
    assert code == 0, err
    odd = json.loads(out)
    assert odd["periods"] == plain["periods"] == 160 and odd["metrics"] == plain["metrics"]
    assert odd["events"][-1]["event"] == "P06 force sensor unusable\n(stale)"
    code, out, err, _ = _run(capsys, _argv("learn", path, tmp_path), path)
    assert code == 0, err
    assert "learned from 1 weld" in out


def test_report_plots_a_weld_that_ended_before_its_first_period(capsys, tmp_path, weld):
    """A weld stopped by a start-up check logs no period, only its exit and end rows."""
    lines = _lines(weld)
    path = _copy(
        weld, tmp_path, "none.csv", lines[0] + "".join(line for line in lines if ",exit," in line or ",end," in line)
    )
    png = tmp_path / "none.png"
    code, out, err, _ = _run(capsys, ["report", str(path), "--json", "--plot", str(png)], path)
    assert code == 0, err
    rep = json.loads(out)
    assert rep["periods"] == 0 and rep["metrics"] is None and png.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("command", "make", "manifest_named"),
    [
        ("report", fifo, False),
        ("learn", fifo, False),
        ("identify", fifo, False),
        ("like", manifest_fifo, True),
        ("report", dev_zero, False),
        ("identify", dev_zero, False),
        ("learn", manifest_dev_zero, True),
    ],
)
def test_the_program_neither_hangs_nor_reads_a_device(tmp_path, weld, command, make, manifest_named):
    """The real program on a FIFO or /dev/zero: one line, exit 2, at once (no reader, no writer)."""
    path = make(weld, tmp_path)
    argv = _argv(command, path, tmp_path)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    try:
        done = subprocess.run(
            [sys.executable, "-m", "fswmpc", *argv],
            capture_output=True,
            text=True,
            timeout=PROGRAM_HANG_S,
            env=env,
            cwd=tmp_path,
        )
    except subprocess.TimeoutExpired:
        _unblock(path)
        pytest.fail(f"fswmpc {' '.join(argv)} hangs")
    named = manifest_path(path) if manifest_named else path
    _assert_one_line(done.returncode, done.stdout, done.stderr, 0.0, named, [], argv)


@pytest.mark.parametrize(
    "argv", [["recipe", "check", "{fifo}"], ["simulate", "--scenario", "fig20", "--recipe", "{fifo}"]]
)
def test_a_recipe_that_is_a_fifo_is_refused_at_once(tmp_path, argv):
    """Recipes are opened by the same regular-file reader as logs: a FIFO never makes a command wait."""
    fifo = tmp_path / "recipe.toml"
    os.mkfifo(fifo)
    argv = [a.format(fifo=fifo) for a in argv]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    try:
        done = subprocess.run(
            [sys.executable, "-m", "fswmpc", *argv], capture_output=True, text=True, timeout=PROGRAM_HANG_S, env=env
        )
    except subprocess.TimeoutExpired:
        _unblock(fifo)
        pytest.fail(f"fswmpc {' '.join(argv)} hangs on a FIFO")
    assert done.returncode == 2 and "FIFO" in done.stderr and str(fifo) in done.stderr
    assert "Traceback" not in done.stderr


# ----------------------------------------------------------------------------- the readers, fuzzed


def _good_log_text() -> str:
    rows = [f"{0.05 * k:.2f},{2000 + k},10.5,{550 + k % 3},{4000 + 7 * k}" for k in range(14)]
    return "t_s,rpm_cmd,z_cmd_mm,T_probe_degC,F_N\n" + "\n".join(rows) + "\n"


def _mutations(text: str):
    """Bytes: ``text`` with a slice replaced by arbitrary bytes, or arbitrary bytes."""
    data = text.encode()
    spliced = st.tuples(
        st.integers(0, len(data)), st.integers(0, 40), st.binary(max_size=40) | st.sampled_from([b'"', b"\xef\xbb\xbf"])
    ).map(lambda t: data[: t[0]] + t[2] + data[t[0] + t[1] :])
    return spliced | st.binary(max_size=600)


_FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_FUZZ
@given(data=_mutations(_good_log_text()))
def test_any_bytes_are_a_log_or_the_one_clear_error(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.csv"
        path.write_bytes(data)
        try:
            log = read_log(path)
        except LogFormatError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
        else:
            assert len(log) >= 10


@pytest.fixture(scope="module")
def weld_text(weld) -> str:
    return "".join(_lines(weld)[:60])


@_FUZZ
@given(data=st.data())
def test_any_bytes_are_a_weld_log_or_the_one_clear_error(weld_text, data):
    raw = data.draw(_mutations(weld_text))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.csv"
        path.write_bytes(raw)
        try:
            log = read_weld_log(path)
        except LogFormatError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
        else:
            assert all(isinstance(r["t_s"], str) for r in log.rows)


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=8,
)


@_FUZZ
@given(data=st.data())
def test_any_json_is_a_run_manifest_or_the_one_clear_error(weld, data):
    good = _manifest(weld)
    key = data.draw(st.sampled_from([None, *good]))
    value = data.draw(_JSON)
    doc = value if key is None else {**good, key: value}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "w.csv"
        manifest_path(path).write_text(json.dumps(doc))
        try:
            m = read_run_manifest(path)
        except ConfigError as exc:  # LogFormatError is one
            assert str(manifest_path(path)) in str(exc) and "\n" not in str(exc)
        else:
            assert m.scenario.name == m.data["scenario"] and m.recipe is not None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])  # a report per example
@given(data=st.data())
def test_any_bytes_beside_a_manifest_are_a_report_or_the_one_clear_error(weld, data):
    """Whatever the log holds, ``fswmpc report`` reports it or names what is wrong (the metrics too)."""
    from fswmpc.runtime.report import weld_report

    raw = data.draw(_mutations(weld.read_text()))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.csv"
        path.write_bytes(raw)
        manifest_path(path).write_bytes(manifest_path(weld).read_bytes())
        try:
            rep = weld_report(path)
        except LogFormatError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
        else:  # no more periods than the bytes hold lines (a mutation may turn an exit row into one)
            assert rep.periods <= raw.count(b"\n")
