"""
Planning throughput and cost on this machine (issue: evidence, section 2):
imagined transitions per second (model step + validator score + replay insertion) at m = 100 and
K in {10, 50, 100} per model preset, beside the bare batched model forward (K chained ``WorldModel.step`` calls (``roll_along``) on
the same m start states: no Q-network, validator, sampling or insertion) and the cost of one DQN gradient step,
all measured in the same process.

    python benchmarks/throughput.py            # full
    python benchmarks/throughput.py --quick    # K = 10 only, fewer repeats
Writes benchmarks/results/throughput.json and throughput.md.
"""

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from machine import describe_machine
from stable_baselines3.common.envs import FakeImageEnv

from sb3_dyna import DynaDQN, make_minatar_env
from sb3_dyna.simulators import roll_along

RESULTS = Path(__file__).resolve().parent / "results"


def build(preset: str, horizon: int) -> DynaDQN:
    if preset == "small":
        env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
        policy = "MinAtarPolicy"
    else:
        env = FakeImageEnv(screen_height=84, screen_width=84, n_channels=4)  # Atari-shaped stacks
        policy = "CnnPolicy"
    model = DynaDQN(
        policy,
        env,
        planning_horizon=horizon,
        n_rollouts=100,
        model_arch=preset,
        frame_stack=1 if preset == "small" else 4,
        validator_threshold=1e-6,
        buffer_size=20_000,
        learning_starts=10**9,
        model_learning_starts=10**9,
        seed=0,
    )
    model.learn(300)  # fill the recent buffer with real transitions
    return model


def bare_forward(model: DynaDQN, horizon: int):
    """K chained model steps on 100 recent start states, nothing else: the ceiling planning's throughput aims at."""
    starts, _ = model.recent_buffer.sample_starts(100, np.random.default_rng(0))
    state = model.env_model.start(th.as_tensor(starts.obs, device=model.device), th.as_tensor(starts.reward_history, device=model.device))
    actions = th.zeros((len(starts.obs), horizon), dtype=th.long, device=model.device)

    @th.inference_mode()
    def run() -> None:
        roll_along(model.env_model, state, actions)

    return run


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    horizons = [10] if args.quick else [10, 50, 100]
    presets = ["small", "nature"] if args.quick else ["small", "nature", "oh2015"]
    repeats = 2 if args.quick else 3
    rows = []
    for preset in presets:
        for horizon in horizons:
            if preset == "oh2015" and horizon > 10:
                continue  # minutes per point on 2 CPU cores
            model = build(preset, horizon)  # D scores every frame but accepts all: the full cost of m*K
            model.exploration_rate = 0.1
            seconds = timed(model.plan, repeats)
            bare = timed(bare_forward(model, horizon), repeats)
            model.train(1, 32)
            dqn_step = timed(functools.partial(model.train, 1, 32), 20)
            row = {
                "preset": preset,
                "m": 100,
                "K": horizon,
                "imagined_per_s": round(100 * horizon / seconds, 1),
                "seconds_per_round": round(seconds, 3),
                "bare_forward_per_s": round(100 * horizon / bare, 1),
                "planning_over_bare": round(bare / seconds, 3),
                "dqn_gradient_step_s": round(dqn_step, 4),
                "imagined_per_dqn_step_time": round(100 * horizon / seconds * dqn_step, 2),
            }
            print(row, flush=True)
            rows.append(row)
    result = {"machine": describe_machine(), "command": " ".join([Path(sys.executable).name, *sys.argv]), "rows": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    name = "throughput_quick" if args.quick else "throughput"
    (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2))
    lines = [
        f"# Planning throughput ({result['machine']['cpu']}, {result['machine'].get('torch_threads', result['machine']['cores'])} torch threads on {result['machine']['cores']} cores, torch {result['machine']['torch']})",
        "",
        f"Command: `{result['command']}`",
        "",
        "Planning over bare: the share of the bare batched model forward's throughput that a whole planning round",
        "(Q-network actions, validator scores, replay insertion) keeps; issue 15 asks for at least 0.5.",
        "",
        "| preset | m | K | imagined transitions/s | s per round | bare model forward transitions/s | planning over bare | DQN gradient step (s) | imagined per DQN-step time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['preset']} | {r['m']} | {r['K']} | {r['imagined_per_s']} | {r['seconds_per_round']} | {r['bare_forward_per_s']} | {r['planning_over_bare']} "
        f"| {r['dqn_gradient_step_s']} | {r['imagined_per_dqn_step_time']} |"
        for r in rows
    ]
    (RESULTS / f"{name}.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
