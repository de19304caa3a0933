"""
The measuring stick's rungs on one seed, per MinAtar game (the results README's "rungs on seed S" tables):
final greedy return (mean over the curve), imagined rows injected / Q-updates, per method.

    python benchmarks/rung_table.py --seed 1 [--results benchmarks/results/strong_minatar]

A cell is "–" while the run has not finished (its file missing or ``finished: false``).
"""

import argparse
import json
from pathlib import Path

from methods import PROTOCOLS
from sample_efficiency import result_path

HERE = Path(__file__).resolve().parent
# the results README's row order: the games where the strong DQN learns first (SUITES["minatar"] lists them otherwise)
GAMES = ("Breakout", "Freeway", "SpaceInvaders", "Asterix", "Seaquest")
METHODS = ("dqn_strong", "dqn_strong_updates", "dyna_emulator", "dyna_truth", "dyna_validator_strong", "dyna_emulator_x4")


def cell(path: Path) -> str:
    if not path.exists():
        return "–"
    run = json.loads(path.read_text())
    if not run.get("finished"):
        return "–"
    returns = [point["mean"] for point in run["curve"]]
    curve_mean = sum(returns) / len(returns)
    return f"{returns[-1]:.1f} ({curve_mean:.2f}), {run['imagined'] / 1000:.1f}k / {run['q_updates'] / 1000:.0f}k"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--results", default=str(HERE / "results" / PROTOCOLS["strong"][1]["minatar"]))
    args = parser.parse_args()
    results = Path(args.results)
    print(f"| seed {args.seed}: final (curve mean), imagined / Q-updates | " + " | ".join(f"`{m}`" for m in METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    for game in GAMES:
        cells = [cell(result_path(results, game, method, args.seed)) for method in METHODS]
        print(f"| {game} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
