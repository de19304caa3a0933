"""The benchmark aggregation: what the published tables say must follow from the per-run result files."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_dyna import DynaDQN, make_minatar_env
from sb3_dyna.settings import merged

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
aggregate = pytest.importorskip("aggregate")


PROTOCOL_BUDGET = {"planning_horizon": 10, "planning_freq": 1000, "imagined_train_freq": 1}
X4_BUDGET = {"planning_horizon": 10, "planning_freq": 250, "imagined_train_freq": 4}
TEST_MACHINE = {"cpu": "Test CPU", "cores": 2, "gpu": None, "torch": "2.13.0", "torch_threads": 1}
QUICK_BOOTSTRAP = ["--reps", "200"]  # the tables' estimates do not depend on it; a tenth of the published resamples


def write_run(folder: Path, game: str, method: str, seed: int, final: float, settings: dict | None = None) -> None:
    """A finished run; a planning method's settings default to the protocol's budget, a DQN's to no planning."""
    settings = settings or ({"planning_horizon": 0} if method.startswith("dqn") else PROTOCOL_BUDGET)
    record = {
        "game": game,
        "method": method,
        "seed": seed,
        "finished": True,
        "imagined": 0,
        "q_updates": 10,
        "wall_s": 1.0,
        "settings": settings,
        "curve": [{"step": 50, "mean": final / 2}, {"step": 100, "mean": final}],
        "machine": dict(TEST_MACHINE),
    }
    (folder / f"{game}__{method}__s{seed}.json").write_text(json.dumps(record))


def test_aggregate_normalises_by_dqn_and_ranks_a_better_method(tmp_path, monkeypatch):
    monkeypatch.setattr(aggregate, "random_score", lambda game: 1.0)
    for seed in range(3):
        for game, dqn in (("Breakout", 5.0), ("Freeway", 21.0)):
            write_run(tmp_path, game, "dqn_sa", seed, dqn + seed)  # mean over seeds: dqn + 1
            write_run(tmp_path, game, "dyna_validator", seed, 2 * dqn + seed)  # better on every run
            write_run(tmp_path, game, "dyna_validator_t05", seed, 0.5)  # an ablation, worse than random on every run
    for game in ("Breakout", "Freeway"):
        write_run(tmp_path, game, "dqn_eps", 0, 1.0)  # one seed: the bootstrap has nothing to resample
    write_run(tmp_path, "Asterix", "dyna_validator", 0, 3.0)  # no dqn_sa there: no normaliser, left out of the aggregate
    write_run(tmp_path, "Seaquest", "dqn_sa", 0, 1.5)  # DQN did not learn (0.5 above random): normalising by it
    write_run(tmp_path, "Seaquest", "dyna_validator", 0, 9.0)  # would turn 8 points into 16 DQNs, so it is left out
    write_run(tmp_path, "Breakout", "rollout_dyna", 0, 99.0)  # still running: counted as started, its curve not used
    unfinished = tmp_path / "Breakout__rollout_dyna__s0.json"
    unfinished.write_text(json.dumps({**json.loads(unfinished.read_text()), "finished": False}))
    (tmp_path / "diagnosis.json").write_text(json.dumps({"runs": []}))  # another benchmark's file in the folder: no run
    elsewhere = tmp_path / "Asterix__dyna_validator__s0.json"  # a grid spans machines: this run had a GPU
    elsewhere.write_text(json.dumps({**json.loads(elsewhere.read_text()), "machine": {**TEST_MACHINE, "cores": 16, "gpu": "Test GPU"}}))
    monkeypatch.setattr(sys, "argv", ["aggregate.py", "--results", str(tmp_path), *QUICK_BOOTSTRAP])
    aggregate.main()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["final"]["Breakout"]["dqn_sa"] == {"0": 5.0, "1": 6.0, "2": 7.0}
    assert summary["iqm"]["dqn_sa"] == pytest.approx(1.0)  # (return - random) / (dqn_sa mean - random), IQM of 6 scores
    # Dyna-Validator: (2*dqn + seed - 1) / dqn per run; the IQM drops the lowest and highest of the 6 scores
    scores = sorted((2 * d + s - 1) / d for d in (5.0, 21.0) for s in range(3))
    assert summary["iqm"]["dyna_validator"] == pytest.approx(sum(scores[1:-1]) / 4)
    table = (tmp_path / "summary.md").read_text()
    assert "(23 finished runs of 24 started)" in table.splitlines()[0]
    assert (
        "Machines: 2-core Test CPU, torch 2.13.0 (1 thread): 22 runs; 16-core Test CPU + Test GPU, torch 2.13.0 (1 thread): 1 run" in table
    )
    assert "rollout_dyna" not in summary["final"]["Breakout"]
    assert "Aggregate over 2 game(s) ['Breakout', 'Freeway']" in table
    assert summary["left_out"] == ["Seaquest"] and "Seaquest (dqn_sa 1.50, random 1.00)" in table
    assert "| dyna_validator vs dqn_sa | 1.00" in table  # every Dyna-Validator run beats every DQN run
    assert "| dqn_eps | 0.000 (1 seed: no interval) |" in table
    assert "| dyna_validator vs dqn_eps | 1.00 (1 seed: no interval) |" in table
    # an ablation is compared with every baseline and with Dyna-Validator, each pair once
    assert "| dyna_validator vs dyna_validator_t05 | 1.00" in table and "| dyna_validator_t05 vs dqn_sa | 0.00" in table
    assert "dyna_validator_t05 vs dyna_validator " not in table
    assert (tmp_path / "curve_Asterix.png").exists() and "The learning curves show" not in table  # the paper grid's: every method


def test_aggregate_intervals_are_reproducible(tmp_path, monkeypatch):
    monkeypatch.setattr(aggregate, "random_score", lambda game: 0.0)

    def write_method(method, offset):
        for seed in range(5):  # spread-out scores: different resamples give different interval ends
            for game, scale in (("Breakout", 1.0), ("Freeway", 3.0)):
                write_run(tmp_path, game, method, seed, scale * (offset + seed**2))

    def aggregate_lines(bootstrap_seed):
        monkeypatch.setattr(
            sys, "argv", ["aggregate.py", "--results", str(tmp_path), "--bootstrap-seed", str(bootstrap_seed), *QUICK_BOOTSTRAP]
        )
        aggregate.main()
        table = (tmp_path / "summary.md").read_text().splitlines()
        return [line for line in table if line.startswith(("| dqn_sa |", "| dyna_validator |", "| dyna_validator vs dqn_sa |"))]

    write_method("dqn_sa", 10.0)
    write_method("dyna_validator", 11.0)
    first, again, other_seed = aggregate_lines(0), aggregate_lines(0), aggregate_lines(1)
    # each method's row of the three per-game tables and of the IQM table, and the one comparison
    assert len(first) == 9 and first == again  # same seed: the same intervals, to the last digit
    assert first != other_seed  # the seed is what fixes them (a check that the comparison can fail)
    write_method("dqn_eps", 3.0)  # another method in the folder does not move the others' intervals
    assert aggregate_lines(0) == first


def test_grid_records_each_run_keeps_its_model_and_skips_finished_runs(tmp_path, monkeypatch):
    sample_efficiency = pytest.importorskip("sample_efficiency")
    from sb3_dyna import DynaDQN

    def grid(*methods):
        argv = [
            "sample_efficiency.py",
            "--games",
            "Breakout",
            "--seeds",
            "0",
            "--steps",
            "400",
            "--eval-every",
            "200",
            "--eval-episodes",
            "1",
            "--out",
            str(tmp_path),
            "--methods",
            *methods,
        ]
        monkeypatch.setattr(sys, "argv", argv)
        threads = sample_efficiency.th.get_num_threads()
        try:
            sample_efficiency.main()
        finally:
            sample_efficiency.th.set_num_threads(threads)  # the grid pins 1 thread; leave the test process as it was

    grid("dqn_sa_updates")  # the control reads Dyna-Validator's update count: without that run it must not start
    assert not (tmp_path / "Breakout__dqn_sa_updates__s0.json").exists()
    grid("dqn_sa")
    path = tmp_path / "Breakout__dqn_sa__s0.json"
    record = json.loads(path.read_text())
    assert record["finished"] and record["seed"] == 0 and record["settings"]["planning_horizon"] == 0
    assert [point["step"] for point in record["curve"]] == [200, 400] and "cpu" in record["machine"]
    model = DynaDQN.load(tmp_path / record["model_file"])
    assert model.num_timesteps == 400 and model.planning_horizon == 0
    before = path.read_bytes()
    grid("dqn_sa")  # resumable: a finished run is not run again
    assert path.read_bytes() == before


@pytest.mark.parametrize("checkpoint_every", [None, 100])  # at each evaluation (the default), and between them
def test_grid_goes_on_from_the_last_checkpoint_of_a_run_cut_off(tmp_path, monkeypatch, checkpoint_every):
    sample_efficiency = pytest.importorskip("sample_efficiency")
    argv = [
        "sample_efficiency.py",
        "--games",
        "Breakout",
        "--seeds",
        "0",
        "--steps",
        "600",
        "--eval-every",
        "200",
        "--eval-episodes",
        "1",
        "--out",
        str(tmp_path),
        "--methods",
        "dyna_validator",
    ]
    argv += ["--checkpoint-every", str(checkpoint_every)] if checkpoint_every else []
    cut_at = checkpoint_every or 200
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setattr(sample_efficiency.th, "set_num_threads", lambda n: None)  # leave the test process's threads alone
    # the MinAtar entry's settings, brought forward so that Q-learning, model training and planning run before the cut
    settings = sample_efficiency.method_settings
    early = {
        "learning_starts": 50,
        "model_learning_starts": 50,
        "model_train_freq": 50,
        "model_gradient_steps": 2,
        "validator_gradient_steps": 2,
        "planning_freq": 50,
        "n_rollouts": 8,
        "planning_horizon": 3,
        "target_update_interval": 50,
    }
    monkeypatch.setattr(sample_efficiency, "method_settings", lambda env_id, method: merged(settings(env_id, method), early))

    def state(model):
        """What training holds besides the buffers: counters, and the Q-network's and the model's weights."""
        counters = {
            name: getattr(model, name)
            for name in ("num_timesteps", "_n_updates", "_n_calls", "_n_imagined", "_n_model_updates", "_next_plan", "_next_model_update")
        }
        weights = [
            w.detach().clone()
            for net in (model.q_net, model.q_net_target, model.env_model, model.validator)
            for w in net.state_dict().values()
        ]
        return counters, weights

    saved_states = []
    save = sample_efficiency.save_checkpoint
    monkeypatch.setattr(
        sample_efficiency, "save_checkpoint", lambda model, folder: saved_states.append(state(model)) or save(model, folder)
    )

    class CutOff(Exception):
        pass

    checkpoint = sample_efficiency.Evaluate._on_rollout_start

    def cut_off_after_the_first_checkpoint(self):
        checkpoint(self)
        if self.record.get("checkpoint"):
            raise CutOff  # the session ends right after the first checkpoint

    monkeypatch.setattr(sample_efficiency.Evaluate, "_on_rollout_start", cut_off_after_the_first_checkpoint)
    with pytest.raises(CutOff):
        sample_efficiency.main()
    path = tmp_path / "Breakout__dyna_validator__s0.json"
    cut = json.loads(path.read_text())
    assert not cut["finished"] and cut["checkpoint"]["step"] == cut_at and [p["step"] for p in cut["curve"]] == [200][: cut_at // 200]

    monkeypatch.setattr(sample_efficiency.Evaluate, "_on_rollout_start", checkpoint)
    resumed_models = []
    loaded_states = []
    load = sample_efficiency.load_checkpoint
    monkeypatch.setattr(
        sample_efficiency,
        "load_checkpoint",
        lambda *a: resumed_models.append(load(*a)) or loaded_states.append(state(resumed_models[-1])) or resumed_models[-1],
    )
    sample_efficiency.main()
    (saved_counters, saved_weights), (loaded_counters, loaded_weights) = saved_states[0], loaded_states[0]
    assert loaded_counters == saved_counters and saved_counters["_n_updates"] > 0 and saved_counters["_n_model_updates"] > 0
    assert all(th.equal(a, b) for a, b in zip(saved_weights, loaded_weights, strict=True))
    record = json.loads(path.read_text())
    assert record["finished"] and [p["step"] for p in record["curve"]] == [200, 400, 600]
    assert [r["step"] for r in record["resumed"]] == [cut_at] and "checkpoint" not in record
    (model,) = resumed_models
    # the model went on from the checkpoint with both buffers: every one of the 600 real transitions is in each
    assert model.num_timesteps == 600 and model.replay_buffer.size() == 600 and len(model.recent_buffer) == 600
    assert model._n_updates > saved_counters["_n_updates"] and model._n_model_updates > saved_counters["_n_model_updates"]
    assert record["curve"][: len(cut["curve"])] == cut["curve"]  # the evaluations before the cut are kept as they were
    assert not (tmp_path / "checkpoints" / path.stem).exists()  # a finished run leaves no checkpoint behind


def test_grid_names_the_accepted_methods_for_an_unknown_one(monkeypatch, capsys):
    sample_efficiency = pytest.importorskip("sample_efficiency")
    monkeypatch.setattr(sys, "argv", ["sample_efficiency.py", "--methods", "dqn"])
    with pytest.raises(SystemExit):
        sample_efficiency.main()
    error = capsys.readouterr().err
    assert "--methods" in error and "'dqn'" in error and "dyna_validator_t05" in error
    # each ablation changes one setting of Dyna-Validator's
    methods = pytest.importorskip("methods")
    assert methods.METHODS["dyna_validator_t05"].switches == {"validator_threshold": 0.5}
    assert [methods.METHODS[f"dyna_validator_k{k}"].switches for k in (50, 100)] == [{"planning_horizon": 50}, {"planning_horizon": 100}]


def test_aggregate_refuses_a_bootstrap_without_resamples(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["aggregate.py", "--reps", "0"])
    with pytest.raises(SystemExit):
        aggregate.main()
    assert "--reps 0" in capsys.readouterr().err


def test_aggregate_names_the_methods_when_a_curve_method_has_no_run(tmp_path, monkeypatch, capsys):
    write_run(tmp_path, "Breakout", "dqn_strong", 0, 5.0)
    write_run(tmp_path, "Breakout", "dyna_truth", 0, 5.0)
    monkeypatch.setattr(
        sys, "argv", ["aggregate.py", "--results", str(tmp_path), "--curve-methods", "dyna_truth", "dyna_turth", *QUICK_BOOTSTRAP]
    )
    with pytest.raises(SystemExit):
        aggregate.main()
    error = capsys.readouterr().err
    assert "--curve-methods dyna_turth" in error and "dqn_strong, dyna_truth" in error
    assert not (tmp_path / "summary.md").exists()  # refused before anything was written


def test_strong_protocol_normalises_by_the_strong_dqn_and_reports_the_ceiling_gain_kept(tmp_path, monkeypatch):
    """dqn_strong is the normaliser; each rung's kept fraction is (IQM - 1) / (ceiling IQM - 1)."""
    monkeypatch.setattr(aggregate, "random_score", lambda game: 0.0)
    for seed in range(4):
        for game, dqn in (("Breakout", 4.0), ("Freeway", 20.0)):
            write_run(tmp_path, game, "dqn_strong", seed, dqn)  # normalised 1
            write_run(tmp_path, game, "dyna_emulator", seed, 2.0 * dqn)  # the ceiling: normalised 2, gain 1
            write_run(tmp_path, game, "dyna_truth", seed, 1.5 * dqn)  # keeps half the gain
            write_run(tmp_path, game, "dyna_validator_strong", seed, 0.75 * dqn)  # loses a quarter: -0.25 of the gain
            write_run(tmp_path, game, "dyna_emulator_x4", seed, 3.0 * dqn, X4_BUDGET)  # the ceiling at 4x the imagined data: gain 2
            write_run(tmp_path, game, "dvs_x4_sure", seed, 2.5 * dqn, X4_BUDGET)  # keeps 0.75 of that ceiling's gain
    # a game where the ceiling gained nothing (and the DQN learned too little to enter the aggregate): no share
    for method, value in (("dqn_strong", 0.5), ("dyna_emulator", 0.5), ("dyna_truth", 1.5)):
        write_run(tmp_path, "Asterix", method, 0, value)
    monkeypatch.setattr(sys, "argv", ["aggregate.py", "--protocol", "strong", "--results", str(tmp_path), *QUICK_BOOTSTRAP])
    aggregate.main()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "| Asterix | final | [0] | 0.50 | +0.00 | dyna_truth +1.00 [seeds [0]] |" in (tmp_path / "summary.md").read_text()
    assert summary["iqm"]["dqn_strong"] == pytest.approx(1.0) and summary["ceiling_gain"] == pytest.approx(1.0)
    assert summary["gain_kept"] == pytest.approx({"dyna_truth": 0.5, "dyna_validator_strong": -0.25})
    table = (tmp_path / "summary.md").read_text()
    assert "the strong DQN protocol" in table and "| dyna_truth | 0.50 |" in table
    # per game on common seeds: Breakout's strong DQN 4, ceiling 8, the rung 6: half the gain; curves [r/2, r] average 0.75 r
    assert "| Breakout | final | [0, 1, 2, 3] | 4.00 | +4.00 | dyna_truth +2.00 (0.50 of the ceiling's +4.00) [seeds [0, 1, 2, 3]]" in table
    assert "| Breakout | area | [0, 1, 2, 3] | 3.00 | +3.00 | dyna_truth +1.50 (0.50 of the ceiling's +3.00)" in table
    assert "| dyna_emulator vs dqn_strong | 1.00" in table and "| dyna_truth vs dyna_validator_strong | 1.00" in table
    # each rung is measured against the ceiling of its own planning budget, and only there
    x4 = summary["ceilings"]["dyna_emulator_x4"]
    assert x4["gain"] == pytest.approx(2.0) and x4["gain_kept"] == pytest.approx({"dvs_x4_sure": 0.75})
    assert (
        "| Breakout | final | [0, 1, 2, 3] | 4.00 | +8.00 | dvs_x4_sure +6.00 (0.75 of the ceiling's +8.00) [seeds [0, 1, 2, 3]] |" in table
    )
    # the figures show the rungs, not the screening ablations (dvs_x4_sure), and say so
    assert "The learning curves show dqn_strong, dyna_emulator, dyna_emulator_x4, dyna_truth, dyna_validator_strong (" in table


def test_final_grid_goal_reads_the_budget_from_settings_and_checks_each_target(tmp_path, monkeypatch):
    """dyna_validator_tuned plans at the x4 budget without "_x4" in its name; its control takes its budget; the
    published tables show the paper grid's Dyna-Validator beside them."""
    monkeypatch.setattr(aggregate, "random_score", lambda game: 0.0)
    monkeypatch.setattr(aggregate, "HERE", tmp_path)  # the published folders: results/strong_minatar, results/sample_efficiency
    strong, paper = tmp_path / "results" / "strong_minatar", tmp_path / "results" / "sample_efficiency"
    strong.mkdir(parents=True), paper.mkdir()
    games = {"Breakout": 4.0, "Freeway": 20.0, "SpaceInvaders": 10.0, "Asterix": 2.0, "Seaquest": 1.0}
    for seed in range(3):
        for game, dqn in games.items():
            write_run(paper, game, "dyna_validator", seed, 0.5 * dqn)
            write_run(paper, game, "dqn_sa", seed, 0.6 * dqn)  # another method of that grid: not shown
            write_run(tmp_path, game, "dqn_strong", seed, dqn)
            write_run(tmp_path, game, "dyna_emulator_x4", seed, 2.0 * dqn, X4_BUDGET)  # gain 1
            # above the strong DQN on 3 games (1.5x), below it on 2 (0.9x): IQM of (0.9, 0.9, 1.5, 1.5, 1.5) x 3 seeds
            tuned = (1.5 if game in ("Breakout", "Freeway", "SpaceInvaders") else 0.9) * dqn
            write_run(tmp_path, game, "dyna_validator_tuned", seed, tuned, {**X4_BUDGET, "planning_horizon": 5})
            write_run(tmp_path, game, "dqn_strong_validator_tuned_updates", seed, 1.1 * dqn)
    for run in tmp_path.glob("*.json"):
        run.rename(strong / run.name)
    monkeypatch.setattr(sys, "argv", ["aggregate.py", "--protocol", "strong", *QUICK_BOOTSTRAP])
    aggregate.main()
    summary = json.loads((strong / "summary.json").read_text())
    assert summary["iqm"]["dyna_validator_paper"] == pytest.approx(0.5) and "dqn_sa" not in summary["methods"]
    kept = summary["ceilings"]["dyna_emulator_x4"]["gain_kept"]
    assert set(kept) == {"dyna_validator_tuned", "dqn_strong_validator_tuned_updates"}
    assert "dyna_validator_tuned" not in summary["ceilings"].get("dyna_emulator", {}).get("gain_kept", {})
    goal = summary["goal"]
    assert goal["above dqn_strong on >= 3 of 5 games (final return)"]["measured"].startswith("3 of 5")
    assert goal["above dqn_strong on >= 3 of 5 games (final return)"]["met"]
    # 15 scores (6 at 0.9, 9 at 1.5), 3 trimmed from each end (rliable's trimmed mean): (3 * 0.9 + 6 * 1.5) / 9 = 1.30
    iqm_goal = goal["IQM >= 1.2x dqn_strong's"]
    assert iqm_goal["met"] and "1.30x" in iqm_goal["measured"]
    # on 2 of 5 games every run is below the control's (0.9 < 1.1), on 3 above it: P(improvement) = 0.6; the seeds
    # agree, so every bootstrap sample gives 0.6 and the interval is above 0.5
    poi = goal["P(improvement) over dqn_strong_validator_tuned_updates > 0.5, interval above 0.5"]
    assert poi["measured"] == "0.60 [0.60, 0.60]" and poi["met"]
    assert not goal["at least half of dyna_emulator_x4's gain kept"]["met"]  # 0.30 of the gain
    assert kept["dyna_validator_tuned"] == pytest.approx(0.30)


def test_tuning_study_starts_from_the_protocol_resumes_and_adopts_only_what_fresh_seeds_confirm(tmp_path, monkeypatch):
    tune = pytest.importorskip("tune")
    import optuna

    def study(trials, *extra):
        argv = [
            "tune.py",
            "--method",
            "dqn_strong",
            "--trials",
            str(trials),
            "--steps",
            "300",
            "--eval-every",
            "150",
            "--out",
            str(tmp_path),
            *extra,
        ]
        monkeypatch.setattr(sys, "argv", argv)
        threads = tune.th.get_num_threads()
        try:
            tune.main()
        finally:
            tune.th.set_num_threads(threads)
        return json.loads((tmp_path / "Breakout__dqn_strong.json").read_text())

    summary = study(1)
    # trial 0 is the strong protocol itself: the grid's dqn_strong settings, nothing sampled
    grid_settings = tune.settings_of("Breakout", "dqn_strong", "minatar")
    trial0 = json.loads((tmp_path / "trials" / "Breakout__dqn_strong__t0.json").read_text())
    assert trial0["settings"] == grid_settings and summary["default"]["params"] == {
        k: grid_settings[k] for k in tune.SPACES["dqn_strong"][1]
    }
    assert summary["default"]["value"] == pytest.approx(sum(p["mean"] for p in trial0["curve"]) / 2)  # the curve's mean, 2 points
    # an interrupted sitting leaves a running trial: the next sitting marks it failed and still completes the budget
    journal = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(tmp_path / "Breakout__dqn_strong.journal")))
    optuna.load_study(study_name="Breakout__dqn_strong", storage=journal).ask()
    summary = study(3)
    assert summary["finished"] and [t["number"] for t in summary["trials"]] == [0, 2, 3]
    assert all(json.loads((tmp_path / "trials" / f"Breakout__dqn_strong__t{n}.json").read_text())["finished"] for n in (0, 2, 3))
    assert summary["best"]["value"] == max(t["value"] for t in summary["trials"])
    # interrupted during the defaults' own run: the next sitting queues the defaults again
    fresh = tmp_path / "fresh"
    monkeypatch.setattr(sys, "argv", ["tune.py", "--method", "dqn_strong", "--trials", "0", "--out", str(fresh)])
    tune.main()  # queues the defaults, runs nothing
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(fresh / "Breakout__dqn_strong.journal")))
    optuna.load_study(study_name="Breakout__dqn_strong", storage=storage).ask()  # the defaults' run starts, the sitting dies
    monkeypatch.setattr(
        sys, "argv", ["tune.py", "--method", "dqn_strong", "--trials", "1", "--steps", "300", "--eval-every", "150", "--out", str(fresh)]
    )
    tune.main()
    again = json.loads((fresh / "Breakout__dqn_strong.json").read_text())
    assert again["default"] is not None and again["default"]["params"] == summary["default"]["params"] and again["default"]["number"] == 1


def test_tuning_adopts_the_best_trial_only_if_fresh_seeds_confirm_it(tmp_path, monkeypatch):
    tune = pytest.importorskip("tune")
    defaults = {k: tune.settings_of("Breakout", "dqn_strong", "minatar")[k] for k in tune.SPACES["dqn_strong"][1]}
    confirm_gain = {}

    def fake_run(game, method, suite, seed, steps, eval_every, params, path, extra):
        # the study favours any change from the defaults; on the fresh seeds the sign of confirm_gain decides
        score = (0.0 if params == defaults else 1.0) if "trial" in extra else (confirm_gain[seed] if extra["which"] == "best" else 0.0)
        path.write_text(json.dumps({"which": extra.get("which"), "seed": seed, "finished": True, "curve": [{"mean": score}]}))
        return score

    monkeypatch.setattr(tune, "train_and_score", fake_run)
    for gains, adopted in (({1: -1.0, 2: 0.5}, False), ({1: 1.0, 2: 0.5}, True)):
        confirm_gain.update(gains)
        for old in (tmp_path / "confirm").glob("*.json"):
            old.unlink()
        monkeypatch.setattr(
            sys, "argv", ["tune.py", "--method", "dqn_strong", "--trials", "3", "--out", str(tmp_path), "--confirm", "1", "2"]
        )
        tune.main()
        summary = json.loads((tmp_path / "Breakout__dqn_strong.json").read_text())
        assert summary["default"]["value"] == 0.0 and summary["best"]["number"] != 0
        assert summary["confirm_gain"] == pytest.approx(sum(gains.values()) / 2) and summary["adopt"] is adopted


def test_a_joining_tuning_worker_shares_the_budget_and_leaves_the_other_workers_trial_running(tmp_path, monkeypatch):
    """Two workers on one study (one core each): the second (--join) counts the first's running trial toward the
    budget, neither fails it nor queues the defaults again, and the two together run exactly --trials trials."""
    tune = pytest.importorskip("tune")
    import optuna

    runs = []

    def fake_run(game, method, suite, seed, steps, eval_every, params, path, extra):
        runs.append(extra["trial"])
        return float(len(runs))

    monkeypatch.setattr(tune, "train_and_score", fake_run)
    monkeypatch.setattr(sys, "argv", ["tune.py", "--method", "dqn_strong", "--trials", "0", "--out", str(tmp_path)])
    tune.main()  # the first worker queues the defaults ...
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(tmp_path / "Breakout__dqn_strong.journal")))
    first = optuna.load_study(study_name="Breakout__dqn_strong", storage=storage)
    running = first.ask()  # ... and is running them
    monkeypatch.setattr(sys, "argv", ["tune.py", "--method", "dqn_strong", "--trials", "3", "--out", str(tmp_path), "--join"])
    tune.main()
    assert len(runs) == 2 and running.number not in runs  # the budget of 3 less the other worker's trial
    states = {t.number: t.state for t in first.get_trials()}
    assert states[running.number] == optuna.trial.TrialState.RUNNING
    assert sum(t.user_attrs.get("defaults", False) for t in first.get_trials()) == 1
    first.tell(running, 0.5)
    assert len(first.get_trials(states=(optuna.trial.TrialState.COMPLETE,))) == 3


def test_diagnosis_reads_a_saved_runs_q_values_and_termination_head(tmp_path, monkeypatch):
    """diagnose_run.py on a saved run with a termination head: its Q statistics bound the Q-values of the first
    state it sees, and per threshold a recall and a false-alarm rate that only grow as the threshold falls."""
    import numpy as np
    import torch as th

    from sb3_dyna import DynaDQN, make_minatar_env

    diagnose_run = pytest.importorskip("diagnose_run")
    monkeypatch.setattr(diagnose_run, "RESULTS", tmp_path)
    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env("MinAtar/Breakout-v1", seed=0),
        seed=0,
        learning_starts=100,
        model_learning_starts=100,
        model_train_freq=100,
        model_gradient_steps=20,
        model_predict_termination=True,
    )
    model.learn(600)
    model.save(tmp_path / "models" / "Breakout__dvs_test__s0")
    result = diagnose_run.diagnose("Breakout__dvs_test__s0", steps=400)
    with th.no_grad():
        first = model.q_net(th.as_tensor(make_minatar_env("MinAtar/Breakout-v1", seed=5).reset())).numpy()
    assert result["q_min"] <= first.min() and first.max() <= result["q_max"]
    assert result["real_terminations"] > 0
    recalls = [result["termination_head"][str(t)]["recall"] for t in diagnose_run.THRESHOLDS]
    alarms = [result["termination_head"][str(t)]["false_alarm_rate"] for t in diagnose_run.THRESHOLDS]
    assert np.all(np.diff(recalls) >= 0) and np.all(np.diff(alarms) >= 0)  # THRESHOLDS fall
    # the model's one-step predictions by the real outcome: every state counted once, an exact frame is needed for a right transition
    by_outcome = result["one_step_by_outcome"]
    assert sum(v["steps"] for v in by_outcome.values()) == 400 and by_outcome["terminal"]["steps"] == result["real_terminations"]
    assert all(0 <= v["transition_right"] <= v["frame_exact"] <= 1 for v in by_outcome.values())


def test_random_play_with_a_frame_history_records_the_same_game_stacked_on_the_channel_axis():
    """random_play(frame_stack=4) plays the same seeded game as frame_stack=1: its observations are the last four
    frames on the channel axis, newest last, zero-padded at each episode's start as VecFrameStack pads them, and
    its next frames are the unstacked run's."""
    random_play = pytest.importorskip("random_play").random_play
    single, stacked = random_play("MinAtar/Breakout-v1", 300, 10), random_play("MinAtar/Breakout-v1", 300, 10, frame_stack=4)
    channels = single.spec.frame_size
    assert stacked.spec.obs_shape == (4 * channels, 10, 10) and stacked.spec.frame_shape == single.spec.frame_shape
    frames, history, episodes = single.train.obs[:, 0], stacked.train.obs[:, 0], single.train.episode_ids[:, 0]
    assert (history[:, -channels:] == frames).all() and (stacked.train.next_frames == single.train.next_frames).all()
    same_episode = np.flatnonzero(episodes[3:] == episodes[:-3]) + 3
    assert len(same_episode) > 200 and (history[same_episode, :channels] == frames[same_episode - 3]).all()
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    assert len(starts) > 1 and not history[starts, : 3 * channels].any()


def test_tuning_trial_zero_takes_unset_settings_from_dynadqn_defaults():
    # dvs_x4_sure_lr4 sets K (the YAML's 10) and the planning frequency (250) but leaves the calibrated rule's quantile
    # at DynaDQN's default: trial 0 must run exactly what the grid method runs
    tune = pytest.importorskip("tune")
    names = tune.SPACES["dvs_x4_sure_lr4"][1]
    values = tune.protocol_values("SpaceInvaders", "dvs_x4_sure_lr4", "minatar", names)
    assert values == {"planning_horizon": 10, "validator_real_quantile": 0.1, "planning_freq": 250}


def test_the_tuned_config_is_the_adopted_trial_of_the_committed_study():
    """zoo_configs/dyna_dqn_tuned.yml's settings are the tuned method's switches with the study's best trial over them
    (less the grid's table-only logging), and the committed study adopted that trial: editing one without the other
    fails here."""
    methods = pytest.importorskip("methods")
    tune = pytest.importorskip("tune")
    from sb3_dyna.zoo_variants import TUNED

    study = json.loads((tune.RESULTS / "Breakout__dvs_x4_sure_lr4_1step.json").read_text())
    assert study["finished"] and study["adopt"] is True and not study["best"]["defaults"]
    tuned_method = {k: v for k, v in methods.METHODS["dvs_x4_sure_lr4_1step"].switches.items() if k != "ground_truth_metrics"}
    assert TUNED == merged(tuned_method, study["best"]["params"])
    assert methods.METHODS["dyna_validator_tuned"].config == "dyna_dqn_tuned.yml"


def test_every_grid_method_is_a_valid_dynadqn_configuration_on_every_game():
    """A misspelt or out-of-range switch fails here, not half an hour into a grid run."""
    sample_efficiency = pytest.importorskip("sample_efficiency")
    methods = pytest.importorskip("methods")
    from sb3_dyna import DynaDQN

    for game in ("Breakout", "Freeway", "SpaceInvaders", "Asterix", "Seaquest"):
        for method in methods.METHODS:
            settings = sample_efficiency.method_settings(f"MinAtar/{game}-v1", method)
            DynaDQN.check_settings({k: v for k, v in settings.items() if k not in methods.BENCHMARK_SWITCHES})
    bad = {**methods.METHODS["dvs_x4_sure_lr4_1step"].switches, "model_curriculum_switch": [3000]}
    with pytest.raises(ValueError, match="model_curriculum_switch"):
        DynaDQN.check_settings(bad)


def test_every_method_names_real_relations_and_the_grid_reads_its_settings_from_the_zoo_configs():
    """A method's update-matched reference and config exist, and its settings are its config's entry with its
    switches over them, so a zoo config edit reaches the grid (the tuned method runs dyna_dqn_tuned.yml)."""
    methods = pytest.importorskip("methods")
    sample_efficiency = pytest.importorskip("sample_efficiency")
    import yaml

    for name, method in methods.METHODS.items():
        assert method.matches_updates_of in (None, *methods.METHODS), name
        assert (sample_efficiency.ROOT / "zoo_configs" / method.config).exists(), name
        assert method.protocol in methods.PROTOCOLS, name
    entry = yaml.safe_load((sample_efficiency.ROOT / "zoo_configs" / "dyna_dqn_tuned.yml").read_text())["MinAtar/Asterix-v1"]
    settings = sample_efficiency.method_settings("MinAtar/Asterix-v1", "dyna_validator_tuned")
    assert settings.pop("ground_truth_metrics") is True and settings == {k: v for k, v in entry.items() if k in settings}
    assert settings["planning_horizon"] == 5
    assert settings["validator_training_kwargs"]["real_quantile"] == pytest.approx(0.1858, abs=1e-4)
    # a method's switch of one group key keeps the entry's other keys of that group
    frame_prior = sample_efficiency.method_settings("MinAtar/Asterix-v1", "dyna_sampled_frame_prior")
    assert frame_prior["model_kwargs"] == {"arch": "small", "frame_prior": 32}
    assert frame_prior["planner_kwargs"] == {"ground_truth_draws": 64}
    with pytest.raises(KeyError, match=r"dyna_dqn_tuned\.yml"):
        sample_efficiency.method_settings("PongNoFrameskip-v4", "dyna_validator_tuned")


def test_atari_table_shows_the_validators_ground_truth_where_a_run_measured_it(tmp_path, monkeypatch):
    atari_table = pytest.importorskip("atari_table")
    write_run(tmp_path, "Pong", "dqn_strong", 0, -20.0)
    write_run(tmp_path, "Pong", "dyna_validator_strong", 0, -19.0)
    path = tmp_path / "Pong__dyna_validator_strong__s0.json"
    truth = {"judged": 2000, "precision": 0.5, "recall": 0.25}
    record = json.loads(path.read_text())
    path.write_text(
        json.dumps(
            {
                **record,
                "command": "grid",
                "curve": [{**p, "imagined": 7, "q_updates": 9, "wall_s": 3.0} for p in record["curve"]],
                "validator_truth": truth,
            }
        )
    )
    dqn = tmp_path / "Pong__dqn_strong__s0.json"
    record = json.loads(dqn.read_text())
    dqn.write_text(
        json.dumps({**record, "command": "grid", "curve": [{**p, "imagined": 0, "q_updates": 9, "wall_s": 2.0} for p in record["curve"]]})
    )
    monkeypatch.setattr(sys, "argv", ["atari_table.py", "--results", str(tmp_path)])
    atari_table.main()
    table = (tmp_path / "summary.md").read_text()
    assert "| Pong | dyna_validator_strong | 0 | 100 | -19.0 | -9.5 | 7 | 9 | 0.50 / 0.25 (2,000 judged) | 3 |" in table
    assert "| Pong | dqn_strong | 0 | 100 | -20.0 | -10.0 | 0 | 9 | – | 2 |" in table
    # a run still going (seed 1): its last evaluation's running totals; a model never right and nothing accepted: no rates
    going = {**json.loads(path.read_text()), "seed": 1, "finished": False, "validator_truth": None}
    going["curve"] = [{**p, "validator_truth": {"judged": 900, "precision": None, "recall": None}} for p in going["curve"]]
    (tmp_path / "Pong__dyna_validator_strong__s1.json").write_text(json.dumps(going))
    atari_table.main()
    assert (
        "| Pong | dyna_validator_strong | 1 | 100 (unfinished) | -19.0 | -9.5 | 7 | 9 | – / – (900 judged) | 3 |"
        in (tmp_path / "summary.md").read_text()
    )


def test_validator_truth_intervals_are_differences_of_the_running_totals():
    validator_truth = pytest.importorskip("validator_truth")
    totals = [None, (100, 0, 0, 0), (300, 40, 10, 8), (600, 140, 60, 38)]  # judged, correct, accepted, accepted_correct
    curve = [
        {"step": 10_000 * (i + 1), **({"validator_truth": dict(zip(validator_truth.COUNTS, t, strict=True))} if t else {})}
        for i, t in enumerate(totals)
    ]
    rows = validator_truth.intervals(curve)
    assert [row["step"] for row in rows] == [20_000, 30_000, 40_000]  # an evaluation before planning logged nothing
    assert rows[0]["right"] == 0.0 and rows[0]["precision"] is None and rows[0]["recall"] is None  # nothing right, nothing accepted
    # 30k: 200 judged, 40 right, 10 accepted of which 8 right; 40k: 300 judged, 100 right, 50 accepted, 30 right
    assert (rows[1]["right"], rows[1]["precision"], rows[1]["recall"]) == (0.2, 0.8, 0.2)
    assert (rows[2]["judged"], rows[2]["right"], rows[2]["precision"], rows[2]["recall"]) == (300, pytest.approx(1 / 3), 0.6, 0.3)
    # a planning round after the last evaluation: the run's final totals add a last interval of its own
    tail = validator_truth.intervals(curve, dict(zip(validator_truth.COUNTS, (700, 190, 70, 48), strict=True)))
    assert tail[:3] == rows and tail[3]["after_last_evaluation"] and (tail[3]["judged"], tail[3]["precision"]) == (100, 1.0)
    assert validator_truth.intervals(curve, curve[-1]["validator_truth"]) == rows  # no round after it: nothing added


def test_validator_truth_tables_finished_runs_with_their_counts(tmp_path, monkeypatch):
    validator_truth = pytest.importorskip("validator_truth")
    for seed, finished in ((0, True), (1, False)):
        write_run(tmp_path, "Breakout", "dyna_validator_strong", seed, 5.0)
        path = tmp_path / f"Breakout__dyna_validator_strong__s{seed}.json"
        record = json.loads(path.read_text())
        totals = [
            dict(zip(validator_truth.COUNTS, t, strict=True)) for t in ((0, 0, 0, 0), (400, 100, 40, 30))
        ]  # nothing judged by step 50
        curve = [
            {**point, "step": step, "validator_truth": t} for point, step, t in zip(record["curve"], (50_000, 100_000), totals, strict=True)
        ]
        run_totals = {**totals[-1], "precision": 0.75, "recall": 0.3}  # as PlanningDiagnostics.validator_truth_totals writes them
        path.write_text(json.dumps({**record, "steps": 100_000, "finished": finished, "curve": curve, "validator_truth": run_totals}))
    out = tmp_path / "truth"
    monkeypatch.setattr(sys, "argv", ["validator_truth.py", "--results", str(tmp_path), "--out", str(out)])
    validator_truth.main()
    table = out.with_suffix(".md").read_text()
    # right 100 / 400; precision 30 / 40; recall 30 / 100; wrong accepted (40 - 30) / (400 - 100)
    assert "| Breakout | 0 | 100,000 | 400 | 0.25 | 0.75 | 0.30 | 0.03 | –50k – / –; –100k 0.75 (40) / 0.30 (100) |" in table
    assert "| Breakout | 1 |" not in table and "(dyna_validator_strong, 1 runs)" in table  # the unfinished run is left out
    assert out.with_suffix(".png").exists()


def test_rung_table_shows_finished_runs_only(tmp_path, monkeypatch, capsys):
    rung_table = pytest.importorskip("rung_table")
    write_run(tmp_path, "Freeway", "dqn_strong", 1, 20.0)  # curve 10, 20: final 20.0, curve mean 15.00
    write_run(tmp_path, "Freeway", "dyna_emulator", 1, 30.0)
    unfinished = tmp_path / "Freeway__dyna_emulator__s1.json"
    unfinished.write_text(json.dumps({**json.loads(unfinished.read_text()), "finished": False}))
    write_run(tmp_path, "Freeway", "dyna_truth", 2, 40.0)  # another seed: not in seed 1's table
    monkeypatch.setattr(sys, "argv", ["rung_table.py", "--seed", "1", "--results", str(tmp_path)])
    rung_table.main()
    freeway = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| Freeway"))
    cells = [part.strip() for part in freeway.strip("|").split("|")][1:]
    assert cells[rung_table.METHODS.index("dqn_strong")] == "20.0 (15.00), 0.0k / 0k"
    assert cells[rung_table.METHODS.index("dyna_emulator")] == "–"
    assert cells[rung_table.METHODS.index("dyna_truth")] == "–"


def test_a_benchmark_runs_the_package_of_its_own_checkout(tmp_path):
    """A benchmark started in another checkout (a git worktree sharing this venv) must import that checkout's
    sb3_dyna, not the one the editable install points at, and refuse to record a commit for code it did not run."""
    import shutil
    import subprocess

    checkout = tmp_path / "checkout"
    (checkout / "benchmarks").mkdir(parents=True)
    shutil.copy(Path(__file__).resolve().parent.parent / "benchmarks" / "machine.py", checkout / "benchmarks")
    (checkout / "sb3_dyna").mkdir()
    (checkout / "sb3_dyna" / "__init__.py").write_text("WHICH = 'the other checkout'\n")
    run = lambda code: subprocess.run(  # noqa: E731
        [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(checkout / 'benchmarks')!r}); {code}"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    imported = run("import machine, sb3_dyna; print(sb3_dyna.WHICH)")
    assert imported.stdout.strip() == "the other checkout", imported.stderr
    # sb3_dyna imported before machine: from the editable install, so commit() must not vouch for it
    refused = run("import sb3_dyna, machine; machine.commit()")
    assert refused.returncode != 0 and "not from this checkout" in refused.stderr


def test_the_sampled_model_tables_show_each_run_beside_the_references(tmp_path):
    """The online table lists the games the sampling model ran on, each method's final return and curve mean, the
    injected rows' validity; the screen table one row per screen with its validity and bits."""
    sampled_table = pytest.importorskip("sampled_table")
    write_run(tmp_path, "Asterix", "dqn_strong", 0, 1.2)
    write_run(tmp_path, "Asterix", "dyna_sampled", 0, 2.0)
    write_run(tmp_path, "Breakout", "dqn_strong", 0, 5.0)  # no sampled run on Breakout: not shown
    path = tmp_path / "Asterix__dyna_sampled__s0.json"
    record = json.loads(path.read_text())
    truth = {"injected_valid_fraction": 0.7, "injected_rewarded_valid_fraction": 0.25}
    record.update(validator_truth=truth, row_events={"imagined_rewarded_fraction": 0.003})
    path.write_text(json.dumps(record))
    rows = sampled_table.online_table(tmp_path, [0]).splitlines()[2:]
    assert rows == [
        "| Asterix | `dqn_strong` | 0 | 1.20 | 0.90 | 0k | - | - | - | 0k | 1 |",
        "| Asterix | `dyna_sampled` | 0 | 2.00 | 1.50 | 0k | 0.3% | 25.0% | 70.0% | 0k | 1 |",
    ]
    # at equal real steps: a run still going counts once its curve reached the step, the others are cut there
    write_run(tmp_path, "Asterix", "dyna_sampled_frame_prior", 0, 3.0)
    path = tmp_path / "Asterix__dyna_sampled_frame_prior__s0.json"
    record = json.loads(path.read_text())
    for key in ("finished", "wall_s", "q_updates"):
        del record[key]
    path.write_text(json.dumps(record))
    assert "dyna_sampled_frame_prior" not in sampled_table.online_table(tmp_path, [0])
    rows = sampled_table.online_table(tmp_path, [0], at_step=50).splitlines()[2:]
    assert rows[1].startswith("| Asterix | `dyna_sampled` | 0 | 1.00 | 1.00 |")
    assert rows[2] == "| Asterix | `dyna_sampled_frame_prior` | 0 | 1.50 | 1.50 | 0k | - | - | - | - | - |"
    assert sampled_table.online_table(tmp_path, [0], at_step=70).splitlines()[2:] == []  # no evaluation at 70
    screen = {
        "game": "asterix",
        "tag": "mix32",
        "finished": True,
        "settings": {"model": {"n_outcomes": 32, "history": 4}},
        "numbers": {
            "valid_1step": 0.871, "valid_through_k": [0.9, 0.463], "exact_1step": 0.761, "copy_last_exact": 0.335,
            "unseen_mass": 0.012, "rewarded_share_imagined": 0.009, "rewarded_share_emulator": 0.006, "rewarded_valid": 0.0,
            "terminal_share_imagined": 0.041, "terminal_share_emulator": 0.0148, "terminal_valid": 0.195, "bits_per_frame": 1.816, "train_seconds": 740.0, "seconds_per_1000_sampled_steps": 0.85,
        },
    }  # fmt: skip
    (tmp_path / "screen").mkdir()
    (tmp_path / "screen" / "asterix__mix32.json").write_text(json.dumps(screen))
    (line,) = sampled_table.table(tmp_path / "screen").splitlines()[2:]
    assert line.startswith("| asterix | mix32 (n_outcomes 32, history 4) | random | 87.1% | 46.3% | - | 76.1% | 33.5% | 0.012 |")
    screen["settings"]["model"]["time_periods"] = 12
    screen["numbers"]["valid_through_k_policy"] = [0.75, 0.297]
    (tmp_path / "screen" / "asterix__mix32.json").write_text(json.dumps(screen))
    (line,) = sampled_table.table(tmp_path / "screen").splitlines()[2:]
    assert line.startswith("| asterix | mix32 (n_outcomes 32, history 4, time_periods 12) | random | 87.1% | 46.3% | 29.7% | 76.1% |")
    assert "| 4.1% / 1.5% | 19.5% | 1.82 |" in line


def test_the_offline_screens_ground_truth_holds_the_real_step_and_not_another_states():
    """``sampled_screen.py`` calls a drawn step valid when the emulator, restored to the held-out state with fresh
    random numbers, produces it. The step the game really took must then be among 64 draws (MinAtar's randomness
    per step is a sticky action and a spawn: the unseen mass of 64 draws is at most about 0.016 per state), and the
    real next step of a state 30 steps later almost never is."""
    sampled_screen = pytest.importorskip("sampled_screen")
    _, held, n_actions = sampled_screen.collect("asterix", 2000, 90, 2, seed=0)
    assert n_actions == 6 and held.frames.shape == (90, 2, 4, 10, 10) and len(held.snapshots) == 90
    real_found = other_found = distinct = 0
    for i in range(60):
        outcomes = sampled_screen.draw_outcomes(held.snapshots[i], int(held.actions[i]), np.arange(64))
        assert sum(count for count, _ in outcomes.values()) == 64
        distinct += len(outcomes)
        real_found += sampled_screen.outcome(held.next_frames[i], held.rewards[i], held.terminated[i]) in outcomes
        j = i + 30
        other_found += sampled_screen.outcome(held.next_frames[j], held.rewards[j], held.terminated[j]) in outcomes
    assert real_found >= 57
    assert other_found <= 3
    assert distinct / 60 > 1.5  # the draws are fresh (the screen measures 3.76 outcomes per Asterix state)


def test_the_outcome_heads_probe_records_the_agents_play_with_the_context_the_model_reads():
    """``outcome_heads.play``: each transition's newest frame is the previous one's next frame within an episode,
    its history the frames before it, its episode step counts from the reset; at an end the next frame is the
    terminal one and the context starts again (the first frame repeated, previous action 0, step 0)."""
    outcome_heads = pytest.importorskip("outcome_heads")
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    model = DynaDQN("MinAtarPolicy", env, model_class="sampled", model_kwargs={"hidden": 8}, device="cpu")
    data = outcome_heads.play(model, "MinAtar/Breakout-v1", 400, epsilon=0.5, seed=3)
    frames, next_frames, ended, steps = data["frames"], data["next_frames"], data["terminated"], data["episode_steps"]
    assert frames.shape == (400, 4, 4, 10, 10) and ended[:-1].any()  # four frames of history; random Breakout play loses the ball
    going, restart = ~ended[:-1], ended[:-1]
    assert th.equal(frames[1:, -1][going], next_frames[:-1][going])  # the newest frame is the last step's next frame
    assert th.equal(frames[1:, :-1][going], frames[:-1, 1:][going])  # and the history slides by one
    assert th.equal(steps[1:][going], steps[:-1][going] + 1) and th.equal(data["previous_actions"][1:][going], data["actions"][:-1][going])
    after = frames[1:][restart]
    assert (after == after[:, :1]).all() and (steps[1:][restart] == 0).all() and (data["previous_actions"][1:][restart] == 0).all()
    assert all(
        not th.equal(a, b) for a, b in zip(next_frames[:-1][restart], after[:, -1], strict=True)
    )  # the terminal frame, not the reset's
    # trained heads: a copy whose outcome heads alone are re-initialised (or not) and trained; the model is untouched
    dynamics = model.env_model.dynamics
    before = {k: v.clone() for k, v in dynamics.state_dict().items()}
    heads = {f"{name}.{key}" for name in ("outcome_conv", "outcome_fc") for key in getattr(dynamics, name).state_dict()}
    fresh, trained = (outcome_heads.train_heads(dynamics, data, n, seed=0, reset=True) for n in (0, 20))
    assert all(th.equal(v, before[k]) for k, v in dynamics.state_dict().items())
    assert all(th.equal(trained.state_dict()[k], v) for k, v in before.items() if k not in heads)
    inputs = (data["frames"][:, -1], data["next_frames"], data["actions"], data["episode_steps"], data["rewards"], data["terminated"])
    assert sum(trained.head_loss(*inputs)) < sum(fresh.head_loss(*inputs))  # the updates lowered the heads' loss
    tuned = outcome_heads.train_heads(dynamics, data, 0, seed=0, reset=False)
    assert all(th.equal(tuned.state_dict()[k], v) for k, v in before.items())  # no reset: the heads go on as they were


class KnownOutcomes(th.nn.Module):
    """A sampling model of known outcomes at the states of ``data``: outcome 0 is the real next frame on every other
    step (``has_real``), and a frame one cell off it elsewhere; outcomes 1-3 are other wrong frames. Prior 0.2, 0.5,
    0.2, 0.1; outcome 0's cells are sure to sigmoid(5) = 0.993, the others' to sigmoid(3) = 0.953."""

    def __init__(self, real: th.Tensor, has_real: th.Tensor) -> None:
        super().__init__()
        self.real, self.has_real, self.n_outcomes = real, has_real, 4

    def outcome_frames(self, frames, previous_actions, actions, episode_steps):
        n, k = len(self.real), self.n_outcomes
        outcomes = self.real[:, None].repeat(1, k, 1, 1, 1)
        for z in range(k):  # outcome z > 0 flips cell z; outcome 0 flips cell 0 where the step has no real outcome
            flip = th.ones(n, dtype=th.bool) if z else ~self.has_real
            outcomes[flip, z, 0, 0, z] = 1 - outcomes[flip, z, 0, 0, z]
        log_prior = th.log(th.tensor([0.2, 0.5, 0.2, 0.1])).expand(n, k)
        margin = th.tensor([5.0, 3.0, 3.0, 3.0])[None, :, None, None, None]
        return log_prior, (outcomes * 2 - 1) * margin  # logits: the frame's cells above 1/2


class KnownScores(th.nn.Module):
    """A validator that scores every frame alike (logit of 0.3), or an oracle that knows the real frames
    (``real_frames``, in the order the probes score them: a large logit for the real frame, a very negative one else)."""

    def __init__(self, real_frames: th.Tensor | None = None) -> None:
        super().__init__()
        self.real_frames, self.seen = real_frames, 0

    def forward(self, context, frame, actions):
        if self.real_frames is None:
            return th.full((len(frame),), math.log(0.3 / 0.7))
        target = self.real_frames[self.seen : self.seen + len(frame)]
        self.seen += len(frame)
        return th.where((frame.bool() == target).flatten(1).all(1), 30.0, -30.0)

    def probability(self, context, frame, actions):
        return th.sigmoid(self(context, frame, actions))


def known_outcomes_play():
    """An untrained sampling model's 300 steps of Breakout play (the states), with ``KnownOutcomes`` at them."""
    outcome_heads = pytest.importorskip("outcome_heads")
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    model = DynaDQN("MinAtarPolicy", env, model_class="sampled", model_kwargs={"hidden": 8}, device="cpu")
    data = outcome_heads.play(model, "MinAtar/Breakout-v1", 300, epsilon=0.5, seed=3)
    has_real = th.arange(len(data["next_frames"])) % 2 == 0
    return model, data, has_real, KnownOutcomes(data["next_frames"].float(), has_real)


def test_the_validator_choice_probe_reweights_the_prior_by_the_validators_odds():
    """``validator_choice.judge_outcomes`` on ``KnownOutcomes``: a validator that scores every frame alike leaves the
    prior's 0.2 on the real frame; one that knows it (1 for the real frame, about 0 for the rest) puts all the mass
    there and picks it, on the steps where some outcome has it."""
    validator_choice = pytest.importorskip("validator_choice")
    model, data, has_real, known = known_outcomes_play()
    real_frames = data["next_frames"].bool().repeat_interleave(known.n_outcomes, 0)

    flat = validator_choice.judge_outcomes(known, KnownScores(), model.frame_spec, data)
    oracle = validator_choice.judge_outcomes(known, KnownScores(real_frames), model.frame_spec, data)
    for kind in ("rewarded", "terminal", "other"):
        if kind not in flat:
            continue
        rows = {"rewarded": data["rewards"] != 0, "terminal": data["terminated"]}.get(kind)
        if rows is None:
            rows = (data["rewards"] == 0) & ~data["terminated"]
        share = has_real[rows].float().mean().item()
        assert flat[kind]["some_outcome_real"] == pytest.approx(share, abs=1e-4)
        assert flat[kind]["prior"] == pytest.approx(0.2 * share, abs=1e-3) and flat[kind]["reweighted"] == pytest.approx(
            0.2 * share, abs=1e-3
        )
        assert oracle[kind]["reweighted"] == pytest.approx(share, abs=1e-3) and oracle[kind]["best"] == pytest.approx(share, abs=1e-4)
        assert oracle[kind]["real_outcomes_score"] == pytest.approx(1.0 if share else 0.0) and oracle[kind]["other_outcomes_score"] < 1e-6
    assert flat["other"]["steps"] > 200


def test_the_self_judgment_probe_ranks_draws_by_each_signal_with_ties_and_weights_counted():
    """``self_judgment`` on ``KnownOutcomes``: an oracle validator ranks the right draws first (AUC 1, its 10% of the
    prior mass all right, and a redraw among its outcomes right on the half of the states that have one); the least
    sure cell ties the right outcome 0 with the wrong outcome 0 of the other states, so its AUC is (0.8 + 0.1 / 2) /
    0.9 and the top 10% of its ranking is half right; the functions match a brute-force count on random ties."""
    self_judgment = pytest.importorskip("self_judgment")
    model, data, _, known = known_outcomes_play()
    real_frames = data["next_frames"].bool().repeat_interleave(known.n_outcomes, 0)
    columns = self_judgment.draw_signals(known, KnownScores(real_frames), model.frame_spec, data)
    numbers = self_judgment.judge_signals(columns, threshold=0.5, n_outcomes=known.n_outcomes)
    assert numbers["draws_right"] == pytest.approx(0.1, abs=1e-4) and numbers["validator_accepts"] == pytest.approx(0.1, abs=1e-4)
    assert numbers["validator"]["auc"] == pytest.approx(1.0) and numbers["validator_alone"]["precision"] == pytest.approx(1.0)
    assert numbers["least_sure_cell"]["auc"] == pytest.approx(0.85 / 0.9, abs=1e-4)
    assert numbers["least_sure_cell"]["precision_at_validator_share"] == pytest.approx(0.5, abs=1e-4)
    assert numbers["least_sure_cell"]["at_levels"]["0.99"] == {
        "accepts": pytest.approx(0.2, abs=1e-4),
        "precision": pytest.approx(0.5, abs=1e-4),
    }
    assert numbers["validator_and_sure"]["0.99"]["precision"] == pytest.approx(1.0)
    assert numbers["restricted_draw"]["validator"] == {"states": pytest.approx(0.5, abs=1e-4), "precision": pytest.approx(1.0)}
    # the AUC and the precision of a cut against a brute-force count, on scores with many ties
    rng = np.random.default_rng(0)
    score, right, weight = rng.integers(0, 5, 200).astype(float), rng.integers(0, 2, 200).astype(float), rng.random(200)
    pos, neg = right == 1, right == 0
    pairs = weight[pos][:, None] * weight[neg][None, :]
    above = (score[pos][:, None] > score[neg][None, :]) + 0.5 * (score[pos][:, None] == score[neg][None, :])
    assert self_judgment.weighted_auc(score, right, weight) == pytest.approx((pairs * above).sum() / pairs.sum())
    # a cut through the middle of the second group of ties takes the top group whole and half of that one
    top, second = score == 4, score == 3
    share = (weight[top].sum() + 0.5 * weight[second].sum()) / weight.sum()
    hits = (weight * right)[top].sum() + 0.5 * (weight * right)[second].sum()
    expected = hits / (weight[top].sum() + 0.5 * weight[second].sum())
    assert self_judgment.precision_at(score, right, weight, share) == pytest.approx(expected)


def test_the_step_profile_runs_a_benchmark_method_at_its_working_point_and_refuses_the_wrong_protocol(tmp_path, monkeypatch, capsys):
    profile_step = pytest.importorskip("profile_step")
    monkeypatch.setattr(profile_step, "RESULTS", tmp_path)
    method = "dyna_sampled_h8_r40k_sure"
    command = ["profile_step.py", "--env", "MinAtar/Breakout-v1", "--method", method, "--steps", "1100", "--repeats", "1"]
    monkeypatch.setattr(sys, "argv", [*command, "--protocol", "strong", "--threads", "1"])
    with pytest.raises(SystemExit):
        profile_step.main()
    assert f"--method {method} runs on zoo_configs/dyna_dqn_sampled.yml" in capsys.readouterr().err
    monkeypatch.setattr(sys, "argv", [*command, "--protocol", "sampled", "--threads", "1"])
    profile_step.main()
    result = json.loads((tmp_path / f"profile_MinAtar-Breakout-v1_sampled_{method}_threads1.json").read_text())
    settings = result["dyna_settings"]
    # the method's switches over the config's entry: its model settings join the entry's, not replace them
    assert settings["model_kwargs"] == {"arch": "small", "history": 8, "min_cell_confidence": 0.99}
    assert settings["recent_buffer_kwargs"]["buffer_size"] == 40000 and settings["model_class"] == "sampled"
    # the 64-draw ground truth is a measurement beside training, not the method's cost
    assert not settings.get("ground_truth_metrics", False)
    assert result["method"] == method and result["dyna_over_dqn_per_real_step"] > 0
