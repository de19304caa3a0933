"""
Fewer, larger model updates (issue 15: at the defaults the model's updates cost more than all of DQN). The MinAtar
model ("small" preset) trains on the same random-play transitions under schedules of (1-step updates, learning
rate); each is scored on held-out transitions by the share of next frames its 1-step prediction gets exactly right.
Schedules with equal ``updates x learning rate`` make the same progress per real step if the model's learning is
bound by how far it moves, not by how many gradients it sees: the paper's 2,000 and 4,000 updates at 1e-4 beside
half, a third and a quarter as many at two, three and four times the rate.

    python benchmarks/update_schedule.py [--games Breakout SpaceInvaders] [--seeds 0 1] [--schedules 2000@1e-4 1000@2e-4]
Writes benchmarks/results/update_schedule.json and .md (``--tag T``: ``update_schedule_T.*``).
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch as th
from machine import commit, describe_machine
from random_play import fresh_trainer, held_out_exact, random_play

RESULTS = Path(__file__).resolve().parent / "results"
SCHEDULES = ("2000@1e-4", "1000@2e-4", "667@3e-4", "500@4e-4", "4000@1e-4", "2000@2e-4", "1333@3e-4", "1000@4e-4")


def parse_schedule(text: str) -> tuple[int, float]:
    updates, rate = text.split("@")
    return int(updates), float(rate)


def exact_after(play, windows, updates: int, learning_rate: float, seed: int) -> float:
    """Train a fresh model ``updates`` 1-step updates at batch 32 and return its exact share of ``windows``."""
    trainer = fresh_trainer(play, "small", seed)
    trainer.train_model(updates, 32, 1, learning_rate, np.random.default_rng(seed))
    return held_out_exact(trainer.env_model, windows)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--games", nargs="+", default=["Breakout", "SpaceInvaders"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1], help="model initialisation and minibatch draws")
    parser.add_argument("--schedules", nargs="+", default=list(SCHEDULES), help="UPDATES@LEARNING_RATE")
    parser.add_argument("--tag", default="")
    args = parser.parse_args()
    th.set_num_threads(1)
    rows = []
    for game in args.games:
        play = random_play(f"MinAtar/{game}-v1", 8000, 2000)
        windows = play.held_out.sample(2000, 1, np.random.default_rng(10_000))
        for schedule in args.schedules:
            updates, rate = parse_schedule(schedule)
            exact = [round(exact_after(play, windows, updates, rate, seed), 3) for seed in args.seeds]
            rows.append(
                {"game": game, "updates": updates, "learning_rate": rate, "updates_x_rate": round(updates * rate, 4), "exact": exact}
            )
            print(rows[-1], flush=True)
    result = {
        "train_transitions": 8000,
        "held_out": 2000,
        "batch_size": 32,
        "seeds": args.seeds,
        "rows": rows,
        "machine": describe_machine(),
        "commit": commit(),
        "command": " ".join(["python", *sys.argv]),
    }
    name = "update_schedule" + (f"_{args.tag}" if args.tag else "")
    (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2))
    lines = [
        "# Fewer, larger model updates: held-out 1-step exactness on MinAtar random play (8k transitions, batch 32)",
        "",
        f"Command: `{result['command']}` (one torch thread). Seeds {args.seeds}: model initialisation and minibatch draws.",
        "",
        "| game | updates | learning rate | updates x rate | held-out next frames exact, per seed | mean |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['game']} | {r['updates']:,} | {r['learning_rate']:g} | {r['updates_x_rate']:g} | "
        f"{' / '.join(f'{e:.1%}' for e in r['exact'])} | {np.mean(r['exact']):.1%} |"
        for r in rows
    ]
    (RESULTS / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
