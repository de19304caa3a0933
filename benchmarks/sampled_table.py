"""
The offline screen of the sampling world model as a table (``benchmarks/sampled_screen.py`` writes the runs):
one row per game and model tag, validity one step ahead and through five steps, exactness, the copy-last-frame
baseline, the rewarded rows, bits per frame, the cost.

    python benchmarks/sampled_table.py [--results benchmarks/results/sampled_screen]
"""

import argparse
import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "sampled_screen"
GAMES = ("breakout", "space_invaders", "freeway", "asterix", "seaquest")
COLUMNS = (
    "game | model | valid 1 step | valid through 5 | exact 1 step | copy-last exact | unseen mass of 64 draws | "
    "rewarded rows: imagined / emulator | rewarded rows valid | bits per frame | train s | s per 1k samples"
)


def percent(value: float | None) -> str:
    return "-" if value is None else f"{value:.1%}"


def table(folder: Path) -> str:
    runs = [json.loads(path.read_text()) for path in sorted(folder.glob("*.json"))]
    runs = [run for run in runs if run.get("finished")]
    runs.sort(key=lambda run: (GAMES.index(run["game"]) if run["game"] in GAMES else 99, run["tag"]))
    lines = [f"| {COLUMNS} |", "|" + "---|" * (COLUMNS.count("|") + 1)]
    for run in runs:
        n, model = run["numbers"], run["settings"]["model"]
        name = f"{run['tag']} (n_outcomes {model['n_outcomes']}, history {model['history']})"
        lines.append(
            f"| {run['game']} | {name} | {percent(n['valid_1step'])} | {percent(n['valid_through_k'][-1])} | "
            f"{percent(n['exact_1step'])} | {percent(n['copy_last_exact'])} | {n['unseen_mass']:.3f} | "
            f"{percent(n['rewarded_share_imagined'])} / {percent(n['rewarded_share_emulator'])} | {percent(n['rewarded_valid'])} | "
            f"{n['bits_per_frame']:.2f} | {n['train_seconds']:.0f} | {n['seconds_per_1000_sampled_steps']:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", default=str(RESULTS))
    print(table(Path(parser.parse_args().results)))


if __name__ == "__main__":
    main()
