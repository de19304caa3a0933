"""
Atari-100k table: our runs of `sample_efficiency.py --suite atari` beside the published figures.

    python benchmarks/atari_table.py [--results benchmarks/results/atari100k]

Our columns: the last greedy evaluation (mean over its episodes, unclipped game score) and the best
evaluation seen during the run, per method and seed, with the imagined transitions injected, the Q-updates, the
validator's precision and recall against the emulator where the run logged them (`validator_truth`), and the wall
time. `--results benchmarks/results/strong_atari100k` tables the strong protocol's runs.
Published columns, quoted as printed (not re-run here):
  - Zhang et al. 2023 (the Dyna-Validator paper), Table 1: DQN, Dyna-DQN, Dyna-Validator. The paper reports
    the *maximal* score over five training runs, not a mean, and does not state the real-step budget of
    that table, so it is an upper bound and not directly comparable to a single run's final evaluation.
  - SimPLe at 100k steps: Kaiser et al. 2020, "Model-Based Reinforcement Learning for Atari", ICLR.
  - Data-Efficient Rainbow at 100k steps: van Hasselt et al. 2019, "When to use parametric models in
    reinforcement learning?", NeurIPS.
"""

import argparse
import json
from pathlib import Path

from machine import machines_line

HERE = Path(__file__).resolve().parent
PAPER_TABLE_1 = {  # game: (DQN, Dyna-DQN, Dyna-Validator), maximal scores over five runs
    "Pong": (17, 19, 20),
    "SpaceInvaders": (178.25, 190.26, 1783.82),
    "MsPacman": (231.62, 896.30, 7563.21),
    "Qbert": (123.2, 455.24, 5705.63),
}
SIMPLE_100K = {"Pong": 12.8, "Breakout": 16.4, "MsPacman": 1480.0, "Qbert": 1288.8}
DER_100K = {"Pong": -19.3, "MsPacman": 1204.1, "Qbert": 1152.9}


def cell(value) -> str:
    return "–" if value is None else f"{value:g}"


def truth_cell(run: dict) -> str:
    """The validator's precision / recall against ground truth over the run (so far, for a run still going), and the
    frames it judged."""
    truth = run.get("validator_truth") or (run["curve"][-1].get("validator_truth") if run["curve"] else None)  # still going: so far
    if not truth or not truth.get("judged"):
        return "–"
    rate = {key: "–" if truth[key] is None else f"{truth[key]:.2f}" for key in ("precision", "recall")}  # None: nothing accepted / right
    return f"{rate['precision']} / {rate['recall']} ({truth['judged']:,} judged)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", default=str(HERE / "results" / "atari100k"))
    args = parser.parse_args()
    folder = Path(args.results)
    runs = [json.loads(p.read_text()) for p in sorted(folder.glob("*__*__s*.json"))]
    lines = [
        "# Atari-100k: our runs beside the published figures",
        "",
        "Ours: one run per row, greedy evaluation, unclipped game score. `final` = last evaluation, `best` = best",
        "evaluation during the run; `unfinished` rows are runs still going or cut off (their last evaluation so far).",
        "",
        "Validator precision / recall: against the emulator's own next frames during the run (`ground_truth_metrics`;",
        "a frame counts as right within the frame-loss tolerance), where the run measured it.",
        "",
        "| game | method | seed | steps | final | best | imagined injected | Q-updates | validator precision / recall | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        curve = run["curve"]
        if not curve:
            continue
        last = curve[-1]
        status = "" if run.get("finished") else " (unfinished)"
        lines.append(
            f"| {run['game']} | {run['method']} | {run['seed']} | {last['step']}{status} | {last['mean']:.1f} | "
            f"{max(p['mean'] for p in curve):.1f} | {last['imagined']} | {last['q_updates']} | {truth_cell(run)} | {last['wall_s']:.0f} |"
        )
    lines += [
        "",
        "Published (quoted, not re-run):",
        "",
        "| game | paper DQN | paper Dyna-DQN | paper Dyna-Validator | SimPLe 100k | DER 100k |",
        "|---|---|---|---|---|---|",
    ]
    for game, (dqn, dyna, validator) in PAPER_TABLE_1.items():
        lines.append(
            f"| {game} | {cell(dqn)} | {cell(dyna)} | {cell(validator)} | {cell(SIMPLE_100K.get(game))} | {cell(DER_100K.get(game))} |"
        )
    lines += [
        "",
        "Sources: paper Table 1 = Zhang et al. 2023, maximal score over five runs, budget not stated;",
        "SimPLe = Kaiser et al. 2020 (ICLR), 100k steps; DER = van Hasselt et al. 2019 (NeurIPS), 100k steps.",
    ]
    if runs:
        lines += ["", f"Machines: {machines_line(runs)}", f"Command: `{runs[0]['command']}` then `python benchmarks/atari_table.py`"]
    (folder / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
