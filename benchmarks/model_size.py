"""
Cheaper environment models than the MinAtar preset, screened for speed and prediction quality (issue 15: the small
model's update is most of Dyna's cost on MinAtar). Each variant trains on the same random-play transitions and is
scored on held-out ones: milliseconds per update (1-step at batch 32, 5-step at batches 32 and 8) and the share of
held-out next frames its 1-step prediction gets exactly right.

    python benchmarks/model_size.py [--env MinAtar/Breakout-v1] [--updates 2000] [--variants small fc_channels_8] [--tag T]
Writes benchmarks/results/model_size_<env>[_<tag>].json and .md.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from machine import commit, describe_machine
from random_play import fresh_trainer, held_out_exact, random_play

from sb3_dyna.env_model import MODEL_ARCHS, ModelArch
from sb3_dyna.trainer import DynamicsTrainer

RESULTS = Path(__file__).resolve().parent / "results"
SMALL = MODEL_ARCHS["small"]
VARIANTS = {  # name -> (preset, what differs from the small preset)
    "small": (SMALL, "the MinAtar preset: convs 32, 32; hidden 256"),
    "last_conv_16": (ModelArch(((32, 3, 1, 1), (16, 3, 1, 1)), 256, 256, SMALL.validator_convs, True), "last encoder conv 16 channels"),
    "last_conv_8": (ModelArch(((32, 3, 1, 1), (8, 3, 1, 1)), 256, 256, SMALL.validator_convs, True), "last encoder conv 8 channels"),
    "hidden_128": (ModelArch(SMALL.convs, 128, 128, SMALL.validator_convs, True), "hidden and factor width 128"),
    "fc_channels_8": (
        ModelArch(SMALL.convs, 256, 256, SMALL.validator_convs, True, fc_channels=8),
        "1x1 convs to 8 channels around the fc layers",
    ),
    "fc_channels_4": (
        ModelArch(SMALL.convs, 256, 256, SMALL.validator_convs, True, fc_channels=4),
        "1x1 convs to 4 channels around the fc layers",
    ),
}


def ms_per_update(trainer: DynamicsTrainer, updates: int, batch_size: int, horizon: int, lr: float, rng) -> float:
    start = time.perf_counter()
    trainer.train_model(updates, batch_size, horizon, lr, rng)
    return round((time.perf_counter() - start) / updates * 1000, 1)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--env", default="MinAtar/Breakout-v1")
    parser.add_argument("--updates", type=int, default=2000, help="1-step updates at lr 1e-4 before scoring")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), help="default: all")
    parser.add_argument("--tag", default="", help="suffix of the result files' names")
    args = parser.parse_args()
    th.set_num_threads(1)
    play = random_play(args.env, 8000, 2000)
    windows = play.held_out.sample(2000, 1, np.random.default_rng(1))
    rows = []
    for name in args.variants:
        preset, description = VARIANTS[name]
        MODEL_ARCHS[f"screen_{name}"] = preset
        trainer = fresh_trainer(play, f"screen_{name}")
        model = trainer.env_model
        update_rng = np.random.default_rng(0)
        one_step = ms_per_update(trainer, args.updates, 32, 1, 1e-4, update_rng)
        exact = held_out_exact(model, windows)
        five_32 = ms_per_update(trainer, 100, 32, 5, 1e-5, update_rng)
        five_8 = ms_per_update(trainer, 100, 8, 5, 1e-5, update_rng)
        rows.append(
            {
                "variant": name,
                "what": description,
                "parameters": sum(p.numel() for p in model.parameters()),
                "ms_1step_b32": one_step,
                "ms_5step_b32": five_32,
                "ms_5step_b8": five_8,
                "exact_1step": round(exact, 3),
            }
        )
        print(rows[-1], flush=True)
    result = {
        "env": args.env,
        "updates": args.updates,
        "train_transitions": 8000,
        "held_out": 2000,
        "rows": rows,
        "machine": describe_machine(),
        "commit": commit(),
        "command": " ".join(["python", *sys.argv]),
    }
    name = args.env.replace("/", "-") + (f"_{args.tag}" if args.tag else "")
    (RESULTS / f"model_size_{name}.json").write_text(json.dumps(result, indent=2))
    lines = [
        f"# Cheaper models screened on {args.env}: {args.updates} 1-step updates on 8k random-play transitions",
        "",
        f"Command: `{result['command']}` (one torch thread)",
        "",
        "| variant | parameters | ms per update: 1-step, batch 32 | 5-step, batch 32 | 5-step, batch 8 | held-out next frames exact |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['variant']} ({r['what']}) | {r['parameters']:,} | {r['ms_1step_b32']} | {r['ms_5step_b32']} | {r['ms_5step_b8']} | {r['exact_1step']:.1%} |"
        for r in rows
    ]
    (RESULTS / f"model_size_{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
