"""
How deep the environment model stays exactly right, by training schedule (issue 14: imagined rows stop at the
model's first wrong step). Each schedule trains the MinAtar model on the same random-play transitions; on held-out
5-step windows it is rolled out along the real actions as planning rolls it (``DynamicsTrainer.rollout_pairs``), and
the share of rollouts still exactly right at each depth is reported: what a perfect validator would keep.

    python benchmarks/model_depth.py [--game Breakout] [--schedules paper_rates,lr_1e-4,one_step] [--frame-stack 4] [--tag T]
Writes benchmarks/results/model_depth_<game>[_stack<n>][_<T>].json and .md.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from machine import commit, describe_machine
from random_play import fresh_trainer, random_play

RESULTS = Path(__file__).resolve().parent / "results"
# name -> stages of (updates, batch size, horizon, learning rate); 4,000 updates unless named otherwise. The zoo
# entries' curriculum switches after 3,000 and 6,000 updates (about 9,900 in a 100k-step run; the class default,
# as the paper, after 125k); these stages are shortened to fit a screen
SCHEDULES = {
    "paper_rates": [(2000, 32, 1, 1e-4), (1000, 32, 3, 1e-5), (1000, 8, 5, 1e-5)],  # the default stages' batches and rates
    "lr_1e-4": [(2000, 32, 1, 1e-4), (1000, 32, 3, 1e-4), (1000, 8, 5, 1e-4)],  # the first stage's rate throughout
    "one_step": [(4000, 32, 1, 1e-4)],  # no multi-step stage
    "one_step_lr3e-4": [(4000, 32, 1, 3e-4)],  # that at three times the rate: the same cost
    "one_step_12k": [(12000, 32, 1, 1e-4)],  # three times the updates: model_gradient_steps x3 in a 100k run
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--game", default="Breakout")
    parser.add_argument("--schedules", default=",".join(SCHEDULES))
    parser.add_argument("--frame-stack", type=int, default=1, help="frames the model sees (MinAtar's own: 1)")
    parser.add_argument("--tag", default="", help="suffix of the result files, so a screen of other schedules keeps the earlier table")
    args = parser.parse_args()
    th.set_num_threads(1)
    play = random_play(f"MinAtar/{args.game}-v1", 10_000, 3000, frame_stack=args.frame_stack)
    spec = play.spec
    windows = play.held_out.sample(1000, 5, np.random.default_rng(1))
    rows = []
    for name in args.schedules.split(","):
        trainer = fresh_trainer(play, "small")
        update_rng, start = np.random.default_rng(0), time.perf_counter()
        for updates, batch_size, horizon, lr in SCHEDULES[name]:
            trainer.train_model(updates, batch_size, horizon, lr, update_rng)
        w = trainer._tensors(windows)
        _, real_frames, _, imagined_frames, _, is_fake = trainer.rollout_pairs(w)  # depth-major: depth 1's rows first
        exact = (~is_fake.view(5, -1)).float().mean(1).tolist()
        # how far from exact the first step is: wrong cells, against copying the last frame
        first, true = imagined_frames[: len(w.obs)], real_frames[: len(w.obs)]
        wrong = (first != true).flatten(1).sum(1).float().mean().item()
        copy_wrong = (spec.newest(w.obs) != true).flatten(1).sum(1).float().mean().item()
        rows.append(
            {
                "schedule": name,
                "stages": SCHEDULES[name],
                "exact_through_depth": [round(x, 3) for x in exact],
                "exact_rows_per_5_step_rollout": round(sum(exact), 2),
                "wrong_cells_depth_1": round(wrong, 2),
                "copy_last_wrong_cells": round(copy_wrong, 2),
                "seconds": round(time.perf_counter() - start),
            }
        )
        print(rows[-1], flush=True)
    name = args.game + (f"_stack{args.frame_stack}" if args.frame_stack > 1 else "") + (f"_{args.tag}" if args.tag else "")
    result = {
        "game": args.game,
        "frame_stack": args.frame_stack,
        "train_transitions": 10_000,
        "held_out_windows": 1000,
        "rows": rows,
        "machine": describe_machine(),
        "commit": commit(),
        "command": " ".join(["python", *sys.argv]),
    }
    (RESULTS / f"model_depth_{name}.json").write_text(json.dumps(result, indent=2))
    lines = [
        f"# How deep the MinAtar {args.game} model ({args.frame_stack} frame(s) per observation) stays exactly right, by training schedule (random play)",
        "",
        f"Command: `{result['command']}` (one torch thread)",
        "",
        "| schedule: (updates, batch, K, lr) per stage | exact through depth 1 | 2 | 3 | 4 | 5 | exact rows per 5-step rollout | wrong cells per frame at depth 1 (copy-last frame) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['schedule']}: {r['stages']} | "
        + " | ".join(f"{x:.1%}" for x in r["exact_through_depth"])
        + f" | {r['exact_rows_per_5_step_rollout']} | {r['wrong_cells_depth_1']} ({r['copy_last_wrong_cells']}) |"
        for r in rows
    ]
    (RESULTS / f"model_depth_{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
