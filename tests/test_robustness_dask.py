"""The robustness sweep on a real dask.distributed cluster on 127.0.0.1 (a scheduler and two workers
started with Dask's own commands, as the README tells a user) gives the local figures."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from fswmpc.cli import main  # noqa: E402
from fswmpc.recipe import recipe_path  # noqa: E402
from fswmpc.robustness.sweep import SweepSpec, run_sweep  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402


def _dask_cli(*args: str) -> list[str]:
    return [str(Path(sys.executable).with_name("dask")), *args]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1; stopped afterwards."""
    if not Path(sys.executable).with_name("dask").exists():
        pytest.skip("the dask command is not installed beside this Python")
    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    procs = [
        subprocess.Popen(
            _dask_cli(
                "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)
            ),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sched_file.exists(), "the dask scheduler did not start within 60 s"
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for name in ("w1", "w2"):
            procs.append(
                subprocess.Popen(
                    _dask_cli(
                        "worker", address, "--nthreads", "1", "--no-dashboard", "--name", name, "--host", "127.0.0.1"
                    ),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=env,
                    start_new_session=True,
                )
            )
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_a_sweep_on_the_cluster_equals_the_local_one(cluster):
    spec = SweepSpec(load_toml(recipe_path(None)), "paper", ("integral", "mpc"), ("fig23a",), 4, 11)
    remote = run_sweep(spec, scheduler=cluster)
    local = run_sweep(spec, workers=1)
    assert remote.workers == f"dask {cluster}"
    assert [d.index for d in remote.draws] == [0, 1, 2, 3]
    assert remote.draws == local.draws


def test_the_command_takes_the_scheduler_address(cluster, capsys):
    args = ["robustness", "--samples", "2", "--scenarios", "fig23b", "--controllers", "smith", "--json"]
    assert main([*args, "--scheduler", cluster]) == 0
    remote = json.loads(capsys.readouterr().out)
    assert main([*args, "--workers", "1"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert remote["draws"] == local["draws"] and remote["summary"] == local["summary"]


def test_select_chooses_the_same_with_and_without_the_cluster(cluster, tmp_path, capsys, monkeypatch):
    from fswmpc.robustness import tuning

    # one MPC candidate and one draw per sweep (the whole grid and more draws are the same search,
    # only longer; that the draws spread over both workers is the sweep test's)
    monkeypatch.setattr(tuning, "MPC_GRID", tuning.MPC_GRID[8:9])
    monkeypatch.setattr(tuning, "MPC_FINALISTS", 1)
    args = ["select", "--samples", "1", "--scenarios", "fig23a", "--json"]
    assert main([*args, "--scheduler", cluster, "--out", str(tmp_path / "remote.toml")]) == 0
    remote = json.loads(capsys.readouterr().out)
    assert main([*args, "--workers", "1", "--out", str(tmp_path / "local.toml")]) == 0
    local = json.loads(capsys.readouterr().out)
    for key in ("chosen", "ranking", "tuned", "summary", "why"):
        assert remote[key] == local[key], key
    assert (tmp_path / "remote.toml").read_text().split("\n", 2)[2] == (tmp_path / "local.toml").read_text().split(
        "\n", 2
    )[2]
