"""
Sampling speed of the frame-once replay against SB3's ``ReplayBuffer`` on the same real Atari stream
(issue 15: "sampling from the frame-once buffer no slower than SB3's for batch 32 on Atari").

Both buffers receive the same transitions of random play of Breakout (life losses end episodes), fed as SB3's
off-policy loop feeds them; then ``sample(batch)`` is timed on each, in alternating blocks so that load on the
machine falls on both alike. One torch thread. The figure is the ratio of the medians of the blocks.

    python benchmarks/sampling.py [--rows 20000] [--batch 32] [--blocks 20] [--per-block 200]
Writes benchmarks/results/sampling.json and sampling.md.
"""

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from machine import describe_machine
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecTransposeImage

from sb3_dyna import FrameStackReplayBuffer, make_atari_vec_env

RESULTS = Path(__file__).resolve().parent / "results"


def fill(buffers: list[ReplayBuffer], rows: int, seed: int = 0) -> None:
    env = VecTransposeImage(make_atari_vec_env("BreakoutNoFrameskip-v4", n_envs=1, seed=seed))
    rng = np.random.default_rng(seed)
    obs = env.reset()
    for _ in range(rows):
        actions = rng.integers(env.action_space.n, size=1)
        new_obs, rewards, dones, infos = env.step(actions)
        next_obs = new_obs.copy()
        if dones[0]:
            next_obs[0] = infos[0]["terminal_observation"]
        for buffer in buffers:
            buffer.add(obs, next_obs, actions.reshape(-1, 1), rewards, dones, infos)
        obs = new_obs


def block_seconds(buffer: ReplayBuffer, batch: int, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        buffer.sample(batch)
    return (time.perf_counter() - start) / n


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rows", type=int, default=20_000)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--blocks", type=int, default=20)
    parser.add_argument("--per-block", type=int, default=200)
    args = parser.parse_args()
    th.set_num_threads(1)
    space = spaces.Box(0, 255, (4, 84, 84), np.uint8)
    sb3 = ReplayBuffer(args.rows, space, spaces.Discrete(4), device="cpu")
    ours = FrameStackReplayBuffer(args.rows, space, spaces.Discrete(4), device="cpu", n_stack=4)
    fill([sb3, ours], args.rows)
    np.random.seed(0)
    times: dict[str, list[float]] = {"sb3": [], "frame_once": []}
    for _ in range(args.blocks):
        times["sb3"].append(block_seconds(sb3, args.batch, args.per_block))
        times["frame_once"].append(block_seconds(ours, args.batch, args.per_block))
    median = {name: statistics.median(values) for name, values in times.items()}
    result = {
        "machine": describe_machine(),
        "command": " ".join(["python", *sys.argv]),
        "settings": vars(args),
        "median_us_per_batch": {name: round(value * 1e6, 1) for name, value in median.items()},
        "ratio_frame_once_over_sb3": round(median["frame_once"] / median["sb3"], 3),
        "bytes": {"sb3": int(sb3.observations.nbytes + sb3.next_observations.nbytes), "frame_once": int(ours.nbytes)},
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "sampling.json").write_text(json.dumps(result, indent=2))
    lines = [
        "# Sampling speed: frame-once replay against SB3's ReplayBuffer",
        "",
        f"Command: `{result['command']}`; {args.rows} rows of random Breakout play, batch {args.batch}, "
        f"{args.blocks} alternating blocks of {args.per_block} batches, one torch thread.",
        "",
        "| buffer | median time per batch (µs) | bytes stored |",
        "|---|---|---|",
        f"| SB3 `ReplayBuffer` | {result['median_us_per_batch']['sb3']} | {result['bytes']['sb3']:,} |",
        f"| `FrameStackReplayBuffer` | {result['median_us_per_batch']['frame_once']} | {result['bytes']['frame_once']:,} |",
        "",
        f"Ratio frame-once / SB3: **{result['ratio_frame_once_over_sb3']}**.",
    ]
    (RESULTS / "sampling.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
