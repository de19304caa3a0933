"""
Sample efficiency grid (issue: evidence, section 1): the paper's methods under identical settings, on MinAtar
(CPU scale) or on Atari with the paper's 100k-step protocol (`--suite atari`).

Methods: one class, switches only, declared in benchmarks/methods.py and listed with what each controls for in
docs/methods.md (generated from it). The paper protocol's default methods are dqn_eps, dqn_sa, dqn_sa_updates,
rollout_dyna and dyna_validator; the strong protocol's (`--protocol strong`, the measuring stick) dqn_strong,
dqn_strong_updates, dyna_emulator, dyna_truth and dyna_validator_strong. Screening ablations run at 50k steps beside
their references, in a folder of their own, for example:
    python benchmarks/sample_efficiency.py --protocol strong --steps 50000 --games Breakout Freeway --seeds 0 1 \
        --methods dqn_strong dyna_validator_strong dvs_termination dvs_calibrated --out benchmarks/results/screen_50k

Each method's settings are its zoo config's entry for the game (zoo_configs/, the single source), then its switches.
The paper protocol's config, zoo_configs/dyna_dqn.yml, has `minatar` and `atari` anchors; the Atari one
uses data-efficient settings: learning starts 1.6k, target update 2k, train_freq 4. Every run writes its own JSON result
(config, seed, evaluation curve, machine) as it goes; rerunning skips finished runs, so the grid can be
completed over several sittings. Every --checkpoint-every real steps (default: at each evaluation) a run is
checkpointed (model, replay and recent buffers, in the git-ignored checkpoints/ of the results folder); a run cut off
goes on from its last checkpoint when the grid is started again, on fresh environment episodes, and its result file lists each resumption (`resumed`). A run that was
never cut off is the same as before. Runs can be split over processes with --shard I/N.

    python benchmarks/sample_efficiency.py                   # full grid: 5 games x 5 methods x 3 seeds x 100k steps
    python benchmarks/sample_efficiency.py --quick           # minutes: Breakout, 1 seed, 5k steps
    python benchmarks/sample_efficiency.py --protocol strong # the measuring stick: 5 games x 5 methods x 3 seeds
    python benchmarks/aggregate.py                           # tables, curves, rliable aggregates
    python benchmarks/sample_efficiency.py --suite atari --games Pong --methods dqn_sa dyna_validator --seeds 0
                                                             # Atari-100k (400k frames), results in atari100k/
    python benchmarks/sample_efficiency.py --suite atari --methods dqn_sa rollout_dyna dyna_validator \
        dyna_validator_k50 dyna_validator_k100 --seeds 0 1 2 3 4   # the paper's protocol: 4 games, K = 10/50/100
"""

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from fractions import Fraction
from pathlib import Path

import grid_engine
import numpy as np
import torch as th
import yaml
from diagnostic_planners import dyna_keywords
from machine import commit, describe_machine
from methods import METHODS, PROTOCOLS, UPDATE_MATCHED
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_dyna import DynaDQN, make_atari_vec_env, make_minatar_env
from sb3_dyna.envs import MINATAR_MAX_EPISODE_STEPS
from sb3_dyna.settings import merged
from sb3_dyna.zoo import ZOO_KEYS

ROOT = Path(__file__).resolve().parent.parent
SUITES = {  # suite -> (games, environment id, policy, environment maker)
    "minatar": (["Breakout", "Freeway", "Asterix", "SpaceInvaders", "Seaquest"], "MinAtar/{}-v1", "MinAtarPolicy", make_minatar_env),
    "atari": (["Pong", "SpaceInvaders", "MsPacman", "Qbert"], "{}NoFrameskip-v4", "CnnPolicy", make_atari_vec_env),
}


def protocol_of(method: str) -> str:
    return METHODS[method].protocol


def method_settings(env_id: str, method: str) -> dict:
    """A method's DynaDQN settings on an env: its zoo config's entry, then the method's switches over it (in the
    grouped form, a switch of one group key keeping the entry's others)."""
    config = METHODS[method].config
    entries = yaml.safe_load((ROOT / "zoo_configs" / config).read_text())
    if env_id not in entries:
        raise KeyError(f"{method} runs on the entries of zoo_configs/{config}, which has none for {env_id}")
    return merged({k: v for k, v in entries[env_id].items() if k not in ZOO_KEYS}, METHODS[method].switches)


def finite_or_none(totals: dict) -> dict:
    """NaN (a ratio with nothing to count) as JSON null."""
    return {key: None if isinstance(value, float) and value != value else value for key, value in totals.items()}


def write_atomic(path: Path, data: dict) -> None:
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(data, indent=1))
    os.replace(temporary, path)


RESUME_SEED_OFFSET = 100_000  # a resumed run's environments: seed + this x the resumption's number (evaluation: 10,000 + that)
CHECKPOINT_SLOTS = ("a", "b")  # a checkpoint is written into the slot the result file does not name, then named


def save_checkpoint(model: DynaDQN, folder: Path) -> None:
    """What a run needs to go on: the model (networks, optimisers, counters, generators), the replay buffer (imagined
    rows included) and, with planning, the recent real-state buffer (emulator snapshots included)."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "replay.pkl")
    if model.planning_enabled:
        model.save_recent_buffer(folder / "recent.pkl")
    (folder / "complete").touch()  # last: a slot without it was cut off while being written


def load_checkpoint(folder: Path, env, seed: int) -> DynaDQN:
    """The model of ``save_checkpoint`` on a fresh ``env``, its generators reseeded with ``seed``."""
    model = DynaDQN.load(folder / "model.zip", env=env)
    model.load_replay_buffer(folder / "replay.pkl")
    if model.planning_enabled:
        model.load_recent_buffer(folder / "recent.pkl")
    model.set_random_seed(seed)
    return model


class Evaluate(BaseCallback):
    """
    Greedy evaluation every `every` real steps; the result file is rewritten after each. With a checkpoint folder,
    the run is checkpointed every `checkpoint_every` real steps (``save_checkpoint``, at the next rollout's start) and
    the result file names the checkpoint: a run cut off (a session's end, a crash) goes on from there when the grid is
    started again.
    """

    def __init__(self, env, every, episodes, record, path, checkpoints: Path | None = None, checkpoint_every: int | None = None):
        super().__init__()
        self.env, self.every, self.episodes, self.record, self.path, self.checkpoints = env, every, episodes, record, path, checkpoints
        self.checkpoint_every = checkpoint_every or every
        done = (record.get("checkpoint") or {}).get("step", 0)  # a resumed run: where its checkpoint left it
        self.next_at = (done // every + 1) * every
        self.next_checkpoint_at = (done // self.checkpoint_every + 1) * self.checkpoint_every
        self.checkpoint_due = False

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_at:
            self.next_at += self.every
            returns, _ = evaluate_policy(
                self.model, self.env, n_eval_episodes=self.episodes, deterministic=True, return_episode_rewards=True
            )
            point = {
                "step": self.num_timesteps,
                "mean": float(np.mean(returns)),
                "returns": [float(r) for r in returns],
                "q_updates": int(self.model._n_updates),
                "imagined": int(getattr(self.model, "n_imagined", 0)),
                "wall_s": round(time.time() - self.record["started"], 1),
            }
            if self.model.planning_enabled and self.model.ground_truth_metrics:
                point["validator_truth"] = finite_or_none(
                    self.model.diagnostics.validator_truth_totals
                )  # precision/recall so far, vs the emulator
            self.record["curve"].append(point)
            write_atomic(self.path, self.record)
            print(f"  {self.path.stem} step {self.num_timesteps}: return {np.mean(returns):.2f}", flush=True)
        if self.checkpoints is not None and self.num_timesteps >= self.next_checkpoint_at:
            self.next_checkpoint_at += self.checkpoint_every
            self.checkpoint_due = True
        return True

    def _on_rollout_start(self) -> None:
        # here, not at the evaluation: SB3 stores a step's transition after the callbacks of that step, and trains after
        # the rollout; at the next rollout's start every step so far is stored and trained on
        if not self.checkpoint_due:
            return
        self.checkpoint_due = False
        previous = (self.record.get("checkpoint") or {}).get("slot")
        slot = CHECKPOINT_SLOTS[1] if previous == CHECKPOINT_SLOTS[0] else CHECKPOINT_SLOTS[0]
        began = time.time()
        save_checkpoint(self.model, self.checkpoints / slot)
        # the wall clock of the curve includes the saves; their share is kept apart, to subtract where it matters
        self.record["checkpoint_s"] = round(self.record.get("checkpoint_s", 0.0) + time.time() - began, 1)
        self.record["checkpoint"] = {"slot": slot, "step": self.num_timesteps, "wall_s": round(time.time() - self.record["started"], 1)}
        write_atomic(self.path, self.record)


def result_path(folder: Path, game: str, method: str, seed: int) -> Path:
    """Where a run's result file lives: one file per game, method and seed (the tables read it by this name)."""
    return folder / f"{game}__{method}__s{seed}.json"


def results_folder(method: str, args) -> Path:
    """Where a method's result files go: ``--out``, or its protocol's folder of the suite."""
    return Path(
        args.out or ROOT / "benchmarks" / "results" / (PROTOCOLS[protocol_of(method)][1][args.suite] + ("_quick" if args.quick else ""))
    )


def run(game, method, seed, args) -> bool:
    """One cell of the grid: run it, or go on from its checkpoint; False when it cannot run yet (its reference first)."""
    protocol = protocol_of(method)
    out = results_folder(method, args)
    out.mkdir(parents=True, exist_ok=True)
    path = result_path(out, game, method, seed)
    previous = json.loads(path.read_text()) if path.exists() else None
    if previous and previous.get("finished"):
        return True
    _, env_pattern, policy, make_env = SUITES[args.suite]
    env_id = env_pattern.format(game)
    settings = method_settings(env_id, method)
    if method in UPDATE_MATCHED:
        reference = result_path(out, game, UPDATE_MATCHED[method], seed)
        if not reference.exists() or not json.loads(reference.read_text()).get("finished"):
            print(f"skip {path.stem}: needs {reference.name} first", flush=True)
            return False
        # the same number of updates, spread evenly: gradient_steps / train_freq = updates per real step
        target_updates = json.loads(reference.read_text())["q_updates"]
        per_step = Fraction(target_updates / max(args.steps - settings["learning_starts"], 1)).limit_denominator(16)
        settings["gradient_steps"], settings["train_freq"] = max(per_step.numerator, 1), per_step.denominator
    checkpoints = out / "checkpoints" / path.stem
    # a run cut off goes on from its last checkpoint, if it ran with the same settings and budget
    resume = (previous or {}).get("checkpoint")
    if resume and not (
        merged(previous["settings"]) == merged(json.loads(json.dumps(settings)))  # a record in the flat names of 0.1 too
        and previous["steps"] == args.steps
        and (checkpoints / resume["slot"] / "complete").exists()
    ):
        print(f"  {path.stem}: its checkpoint is of other settings or gone; starting again", flush=True)
        resume = None
    if resume:
        record = previous
        # each resumption: where, on which machine and commit; the wall clock counts the time that trained, not the gap
        record.setdefault("resumed", []).append(
            {"step": resume["step"], "machine": describe_machine(), "commit": commit(), "command": " ".join(["python", *sys.argv])}
        )
        record["curve"] = [point for point in record["curve"] if point["step"] <= resume["step"]]
        record["started"] = time.time() - resume["wall_s"]
        print(f"resume {path.stem} at step {resume['step']}", flush=True)
    else:
        shutil.rmtree(checkpoints, ignore_errors=True)  # another run's, or a run's of other settings
        record = {
            "suite": args.suite,
            "protocol": protocol,
            "env_id": env_id,
            "game": game,
            "method": method,
            "seed": seed,
            "steps": args.steps,
            "settings": settings,
            "machine": describe_machine(),
            "command": " ".join(["python", *sys.argv]),
            "commit": commit(),
            "started": time.time(),
            "curve": [],
            "finished": False,
        }
        print(f"run {path.stem}", flush=True)
    # The grid's protocol since its first run: training episodes as MinAtar defines them (no time limit), and
    # evaluation episodes cut at make_minatar_env's default limit, without which a greedy Seaquest agent resting
    # at the surface never ends an episode. Capping training too would need the whole grid rerun.
    train_kwargs = {"max_episode_steps": None} if args.suite == "minatar" else {}
    record["eval_max_episode_steps"] = MINATAR_MAX_EPISODE_STEPS if args.suite == "minatar" else None
    # fresh episodes after a resumption: the environments restart (SB3 resets them in learn()), on seeds of their own
    offset = RESUME_SEED_OFFSET * len(record.get("resumed", []))
    if resume:
        model = load_checkpoint(checkpoints / resume["slot"], make_env(env_id, seed=seed + offset, **train_kwargs), seed + offset)
    else:
        model = DynaDQN(policy, make_env(env_id, seed=seed, **train_kwargs), seed=seed, **dyna_keywords(settings))
    evaluation = Evaluate(
        make_env(env_id, seed=10_000 + seed + offset), args.eval_every, args.eval_episodes, record, path, checkpoints, args.checkpoint_every
    )
    model.learn(args.steps - model.num_timesteps, callback=evaluation, reset_num_timesteps=not resume)
    record.update(
        finished=True,
        wall_s=round(time.time() - record["started"], 1),
        q_updates=int(model._n_updates),
        imagined=int(getattr(model, "n_imagined", 0)),
        model_updates=int(getattr(model, "n_model_updates", 0)),
    )
    if model.planning_enabled and model.ground_truth_metrics:
        record["validator_truth"] = finite_or_none(model.diagnostics.validator_truth_totals)
    judge = getattr(model.planner, "judge", None) if model.planning_enabled else None
    if judge is not None and judge.exhausted:  # Good-Turing: outcomes seen once among the draws of the steps found invalid
        record["ground_truth_unseen_mass"] = judge.unseen / (judge.exhausted * judge.draws)
    if model.planning_enabled:
        repeats = model.diagnostics.first_action_repeat_fraction
        record["first_action_repeat_fraction"] = None if repeats != repeats else repeats  # NaN: it never planned
        record["row_events"] = finite_or_none(model.diagnostics.row_event_fractions)
    if model.planning_enabled and model.needs_emulator:
        record["snapshot_bytes_per_recent_transition"] = model.recent_buffer.snapshot_bytes() / max(len(model.recent_buffer), 1)
    # kept (git-ignored) so that pictures and model-quality checks of a grid agent need no retraining
    model_path = out / "models" / f"{path.stem}.zip"
    model.save(model_path)
    record["model_file"] = str(model_path.relative_to(out))
    record.pop("checkpoint", None)
    write_atomic(path, record)
    shutil.rmtree(checkpoints, ignore_errors=True)  # the run is done: its checkpoints are of no further use
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", choices=sorted(SUITES), default="minatar")
    parser.add_argument("--games", nargs="+", default=None, help="default: every game of the suite")
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="paper", help="the default methods (see above)")
    parser.add_argument("--methods", nargs="+", default=None, choices=sorted(METHODS), metavar="METHOD", help="docs/methods.md")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--checkpoint-every", type=int, default=None, help="real steps between checkpoints (default: --eval-every)")
    parser.add_argument("--shard", default="0/1", help="I/N: run every N-th job starting at I (without the engine)")
    parser.add_argument("--workers", type=int, default=None, help="run the grid on N worker processes of the engine (0: enqueue only)")
    parser.add_argument("--worker", action="store_true", help="join a grid as one worker (with --storage from another machine)")
    parser.add_argument("--allow-dirty", action="store_true", help="let the engine run uncommitted package changes")
    parser.add_argument("--storage", default=None, help="the grid's Optuna RDB storage URL (default: SQLite in the results folder)")
    parser.add_argument("--heartbeat", type=int, default=grid_engine.HEARTBEAT_S, help="seconds between a running cell's heartbeats")
    parser.add_argument("--grace", type=int, default=grid_engine.GRACE_S, help="seconds without a heartbeat after which a cell is retried")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    games = SUITES[args.suite][0]
    if args.quick:
        args.games, args.seeds, args.steps, args.eval_every, args.eval_episodes = games[:1], [0], 5000, 2500, 3
    args.games = args.games or games
    args.methods = args.methods or PROTOCOLS[args.protocol][0]
    unknown = sorted(set(args.games) - set(games))
    if unknown:
        parser.error(f"--games {' '.join(unknown)}: not in the {args.suite} suite; choose from {', '.join(games)}")
    th.set_num_threads(args.threads)
    jobs = [(g, m, s) for s in args.seeds for g in args.games for m in args.methods]
    if args.workers is not None or args.worker:
        return run_on_the_engine(jobs, args)
    index, count = (int(x) for x in args.shard.split("/"))
    for number, job in enumerate(jobs):
        if number % count == index:
            print(f"[{number + 1}/{len(jobs)}]", end=" ", flush=True)
            run(*job, args)


def run_on_the_engine(jobs: list[tuple[str, str, int]], args) -> None:
    """
    The grid as cells of an Optuna study (``grid_engine``): ``--workers N`` enqueues the cells and starts N worker
    processes on this machine; ``--worker`` joins a grid as one worker (another machine, the same ``--storage``).
    """
    folder = Path(args.out or ROOT / "benchmarks" / "results")
    folder.mkdir(parents=True, exist_ok=True)
    storage = args.storage or f"sqlite:///{folder / 'grid.sqlite3'}"
    # one study per grid: the settings that change what a run computes, and where it writes
    name = (
        "grid-"
        + hashlib.sha1(repr((args.suite, args.steps, args.eval_every, args.eval_episodes, args.quick, args.out)).encode()).hexdigest()[:10]
    )
    study = grid_engine.open_study(storage, name, args.heartbeat, args.grace)
    here = commit()
    if not args.worker:
        for game, method, seed in jobs:  # an update-matched control needs its reference in the grid, or finished
            reference = UPDATE_MATCHED.get(method)
            done = reference and result_path(results_folder(reference, args), game, reference, seed)
            if reference and (game, reference, seed) not in jobs and not (done.exists() and json.loads(done.read_text()).get("finished")):
                sys.exit(f"--methods {method} matches the Q-updates of {reference}: add {reference} to the grid, or run it first")
        # update-matched controls after the runs they match, so a worker rarely finds one it cannot run yet
        ordered = sorted(jobs, key=lambda job: job[1] in UPDATE_MATCHED)
        added = grid_engine.enqueue(study, [f"{g}/{m}/{s}" for g, m, s in ordered], here, args.allow_dirty)
        print(f"grid {name} on {storage}: {added} cells enqueued, {len(jobs)} in all; commit {here}", flush=True)
        if not args.workers:
            return
        command = [sys.executable, str(Path(__file__).resolve()), *sys.argv[1:], "--worker", "--storage", storage]
        workers = [subprocess.Popen(command) for _ in range(args.workers)]
        codes = [worker.wait() for worker in workers]
        counts = grid_engine.cell_counts(study)
        missing = sorted(cell for cell, states in counts.items() if not states.get("COMPLETE"))
        print(f"grid {name}: {len(counts) - len(missing)} of {len(counts)} cells complete, worker exit codes {codes}", flush=True)
        if missing:
            sys.exit(f"cells not complete: {missing}; start the grid again to go on")
        return

    def run_cell(cell: str) -> bool:
        game, method, seed = cell.split("/")
        return run(game, method, int(seed), args)

    grid_engine.work(study, run_cell, here)


if __name__ == "__main__":
    main()
