"""The grid on Optuna's storage: workers pull cells, each runs exactly once, a dead worker's cell is retried from its
checkpoint by the next invocation; the device script runs end to end and resumes."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
TINY = ["--games", "Breakout", "--seeds", "0", "--steps", "300", "--eval-every", "150", "--eval-episodes", "1"]


@pytest.fixture
def engine(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    return pytest.importorskip("grid_engine"), pytest.importorskip("sample_efficiency")


def grid(engine, out: Path):
    grid_engine, _ = engine
    (name,) = [s.study_name for s in grid_engine.optuna.get_all_study_summaries(f"sqlite:///{out / 'grid.sqlite3'}")]
    return grid_engine.cell_counts(grid_engine.open_study(f"sqlite:///{out / 'grid.sqlite3'}", name))


def test_two_workers_finish_a_grid_with_every_cell_run_exactly_once(engine, tmp_path, monkeypatch):
    _, sample_efficiency = engine
    argv = ["sample_efficiency.py", *TINY, "--methods", "dqn_sa", "dqn_eps", "rollout_dyna", "--workers", "2", "--out", str(tmp_path)]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setattr(sample_efficiency.th, "set_num_threads", lambda n: None)
    sample_efficiency.main()
    counts = grid(engine, tmp_path)
    assert sorted(counts) == ["Breakout/dqn_eps/0", "Breakout/dqn_sa/0", "Breakout/rollout_dyna/0"]
    assert all(states.get("COMPLETE") == 1 and not states.get("FAIL") for states in counts.values()), counts
    for method in ("dqn_sa", "dqn_eps", "rollout_dyna"):
        record = json.loads((tmp_path / f"Breakout__{method}__s0.json").read_text())
        assert record["finished"] and "resumed" not in record and [p["step"] for p in record["curve"]] == [150, 300]
    # a second invocation finds nothing to do: no cell runs twice
    sample_efficiency.main()
    assert grid(engine, tmp_path) == counts


def test_a_killed_worker_s_cell_is_retried_from_its_checkpoint_by_the_next_invocation(engine, tmp_path, monkeypatch):
    _, sample_efficiency = engine
    base = [*TINY[:4], "--steps", "1500", "--eval-every", "300", "--eval-episodes", "1", "--methods", "dqn_sa", "--out", str(tmp_path)]
    short = ["--heartbeat", "1", "--grace", "3"]
    monkeypatch.setattr(sys, "argv", ["sample_efficiency.py", *base, *short, "--workers", "0"])
    sample_efficiency.main()  # enqueue only
    worker = subprocess.Popen(
        [sys.executable, str(BENCHMARKS / "sample_efficiency.py"), *base, *short, "--worker", "--threads", "1"],
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    result = tmp_path / "Breakout__dqn_sa__s0.json"
    deadline = time.time() + 300
    while time.time() < deadline and not (result.exists() and json.loads(result.read_text()).get("checkpoint")):
        time.sleep(0.5)
    assert worker.poll() is None, "the worker finished before it could be killed"
    worker.send_signal(signal.SIGKILL)  # no goodbye: the trial stays RUNNING, its heartbeat stops
    worker.wait()
    cut = json.loads(result.read_text())
    assert not cut["finished"] and cut["checkpoint"]["step"] >= 300
    monkeypatch.setattr(sys, "argv", ["sample_efficiency.py", *base, *short, "--workers", "1"])
    monkeypatch.setattr(sample_efficiency.th, "set_num_threads", lambda n: None)
    sample_efficiency.main()
    record = json.loads(result.read_text())
    assert record["finished"] and len(record["resumed"]) == 1 and record["resumed"][0]["step"] == cut["checkpoint"]["step"]
    assert grid(engine, tmp_path) == {"Breakout/dqn_sa/0": {"FAIL": 1, "COMPLETE": 1}}


def test_the_device_script_runs_end_to_end_tiny_and_a_second_call_goes_on_where_the_first_stopped(tmp_path):
    """`device_atari.sh --tiny`: Pong's three runs (strong DQN, x4 ceiling, Dyna-Validator) finish with their result
    files and the table; called again it reruns nothing."""
    script = BENCHMARKS / "device_atari.sh"
    env = {**os.environ, "OUT": str(tmp_path), "OMP_NUM_THREADS": "1"}
    first = subprocess.run(["bash", str(script), "--tiny"], env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    records = {
        m: json.loads((tmp_path / f"Pong__{m}__s0.json").read_text()) for m in ("dqn_strong", "dyna_emulator_x4", "dyna_validator_strong")
    }
    assert all(r["finished"] and r["suite"] == "atari" and r["steps"] == 300 for r in records.values())
    assert "| Pong |" in first.stdout
    again = subprocess.run(["bash", str(script), "--tiny"], env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "run Pong" not in again.stdout
    assert all(json.loads((tmp_path / f"Pong__{m}__s0.json").read_text()) == r for m, r in records.items())


def test_a_grid_runs_one_commit_and_no_uncommitted_code(engine, tmp_path):
    """The study is pinned to the commit it was enqueued at: a worker of another commit refuses, as does enqueuing
    from a tree whose package has uncommitted changes (two such trees may differ under one commit)."""
    grid_engine, _ = engine
    study = grid_engine.open_study(f"sqlite:///{tmp_path / 'grid.sqlite3'}", "pinned")
    with pytest.raises(RuntimeError, match="uncommitted"):
        grid_engine.enqueue(study, ["Breakout/dqn_sa/0"], "abc1234+dirty")
    assert grid_engine.enqueue(study, ["Breakout/dqn_sa/0", "Breakout/dqn_eps/0"], "abc1234") == 2
    assert grid_engine.enqueue(study, ["Breakout/dqn_sa/0", "Breakout/dqn_eps/0"], "abc1234") == 0  # enqueued once
    with pytest.raises(RuntimeError, match="runs commit abc1234"):
        grid_engine.enqueue(study, ["Breakout/dqn_sa/0"], "def5678")
    with pytest.raises(RuntimeError, match="runs commit abc1234"):
        grid_engine.work(study, lambda cell: True, "def5678")
