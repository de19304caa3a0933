"""
The offline screen of the sampling world model as a table (``benchmarks/sampled_screen.py`` writes the runs):
one row per game and model tag, validity one step ahead and through five steps, exactness, the copy-last-frame
baseline, the rewarded rows, bits per frame, the cost.

    python benchmarks/sampled_table.py [--results benchmarks/results/sampled_screen]
    python benchmarks/sampled_table.py --online [--seeds 0]    # the online runs beside the grid's, from strong_minatar/
    python benchmarks/sampled_table.py --online --seeds 0 1 2 --at-step 50000   # every run's curve up to 50k steps
    python benchmarks/sampled_table.py --self-judgment   # the validator against the model's own doubt (self_judgment.py)
"""

import argparse
import json
from pathlib import Path

from methods import METHODS

RESULTS = Path(__file__).resolve().parent / "results" / "sampled_screen"
GAMES = ("breakout", "space_invaders", "freeway", "asterix", "seaquest")
COLUMNS = (
    "game | model | held-out play | valid 1 step | valid through 5 | valid through 5, the agent's actions | exact 1 step | copy-last exact | unseen mass of 64 draws | "
    "rewarded rows: imagined / emulator | rewarded rows valid | terminal rows: imagined / emulator | terminal rows valid | "
    "bits per frame | train s | s per 1k samples"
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
        periods = f", time_periods {model['time_periods']}" if model.get("time_periods") else ""
        name = f"{run['tag']} (n_outcomes {model['n_outcomes']}, history {model['history']}{periods})"
        followed = n.get("valid_through_k_policy")  # sampled_screen.py --policy-chains
        play = "random"
        if run["settings"].get("policy"):
            play = "trained agent (also trained on)" if run["settings"].get("policy_trains") else "trained agent"
        lines.append(
            f"| {run['game']} | {name} | {play} | {percent(n['valid_1step'])} | {percent(n['valid_through_k'][-1])} | "
            f"{percent(followed[-1] if followed else None)} | {percent(n['exact_1step'])} | {percent(n['copy_last_exact'])} | {n['unseen_mass']:.3f} | "
            f"{percent(n['rewarded_share_imagined'])} / {percent(n['rewarded_share_emulator'])} | {percent(n['rewarded_valid'])} | "
            f"{percent(n['terminal_share_imagined'])} / {percent(n['terminal_share_emulator'])} | {percent(n['terminal_valid'])} | "
            f"{n['bits_per_frame']:.2f} | {n['train_seconds']:.0f} | {n['seconds_per_1000_sampled_steps']:.2f} |"
        )
    return "\n".join(lines)


ONLINE = Path(__file__).resolve().parent / "results" / "strong_minatar"
# the grid's references at the same protocol and budget (the ceiling also in 2-step rollouts, as short as the model's
# valid ones), then every method of the sampling model's config
REFERENCES = (
    "dqn_strong",
    "dqn_strong_sampled_updates",
    "dqn_strong_emulator_x4_updates",
    "dyna_emulator_x4",
    "dyna_emulator_x4_k2",
    "dyna_validator_tuned",
)
ONLINE_METHODS = REFERENCES + tuple(name for name, method in METHODS.items() if method.config == "dyna_dqn_sampled.yml")
MINATAR = ("Breakout", "Freeway", "SpaceInvaders", "Asterix", "Seaquest")


def mean_of(records: list[dict], key: str, form: str, unit: float = 1.0) -> str:
    """The runs' mean of ``key`` formatted, or "-" where a run still going has not written it."""
    values = [r.get(key) for r in records]
    return "-" if None in values else form.format(sum(values) / len(values) / unit)


def online_table(folder: Path, seeds: list[int], at_step: int | None = None) -> str:
    """Final return (the last evaluation's mean) per game and method, for the seeds run; with the injected rows'
    validity and the wall clock where the run has them. With ``at_step``, every run's curve up to that real step,
    unfinished runs included once they reached it ("final return" is then the evaluation at that step; the counts
    and the wall clock stay the whole run's)."""
    lines = [
        "| game | method | seeds | final return | curve mean | imagined rows | rewarded | rewarded rows valid | valid rows | Q-updates | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for game in MINATAR:
        for method in ONLINE_METHODS:
            runs = [folder / f"{game}__{method}__s{seed}.json" for seed in seeds]
            records = [json.loads(path.read_text()) for path in runs if path.exists()]
            if at_step is None:
                records = [r for r in records if r.get("finished")]
            else:  # the curve up to at_step, of each run that reached it
                records = [{**r, "curve": [p for p in r["curve"] if p["step"] <= at_step]} for r in records]
                records = [r for r in records if r["curve"] and r["curve"][-1]["step"] == at_step]
            if not records or not any((folder / f"{game}__dyna_sampled__s{seed}.json").exists() for seed in seeds):
                continue
            final = sum(r["curve"][-1]["mean"] for r in records) / len(records)
            valid = [r["validator_truth"].get("injected_valid_fraction") for r in records if r.get("validator_truth")]
            valid_text = ", ".join(percent(v) for v in valid) if valid else "-"
            # counted since the rewarded rows' own tally was added (older runs have none)
            rewarded_valid = [r["validator_truth"].get("injected_rewarded_valid_fraction") for r in records if r.get("validator_truth")]
            rewarded_valid_text = ", ".join(percent(v) for v in rewarded_valid) if any(v is not None for v in rewarded_valid) else "-"
            imagined = sum(r.get("imagined", 0) for r in records) / len(records)
            wall = mean_of(records, "wall_s", "{:.0f}")
            curve = sum(sum(p["mean"] for p in r["curve"]) / len(r["curve"]) for r in records) / len(records)
            rewarded = [(r.get("row_events") or {}).get("imagined_rewarded_fraction") for r in records]
            rewarded_text = ", ".join(percent(v) for v in rewarded if v is not None) or "-"
            updates = mean_of(records, "q_updates", "{:.0f}k", 1000)
            lines.append(
                f"| {game} | `{method}` | {','.join(str(r['seed']) for r in records)} | {final:.2f} | {curve:.2f} | "
                f"{imagined / 1000:.0f}k | {rewarded_text} | {rewarded_valid_text} | {valid_text} | {updates} | {wall} |"
            )
    return "\n".join(lines)


SELF_JUDGMENT = Path(__file__).resolve().parent / "results" / "self_judgment"


def accepted(numbers: dict) -> str:
    """A rule's share of the draws accepted and the share of those right, as ``self_judgment.py`` writes them."""
    return f"{numbers['accepts']:.0%}, {numbers['precision']:.0%}"


def redrawn(numbers: dict) -> str:
    """A restricted draw's share of the states that have an outcome to draw and the chance that the draw is right."""
    return f"{numbers['states']:.0%}, {numbers['precision']:.0%}"


def self_judgment_table(folder: Path) -> str:
    """One row per saved model ``self_judgment.py`` read: each signal's ROC AUC for a draw being the real frame, and
    what D > T accepts alone and beside ``min_cell_confidence`` 0.9, 0.99 and 0.999 (share accepted, share of it
    right; "-" in files written before 0.999 was a level), and a draw restricted to the outcomes D accepts, alone and
    with the cells sure (share of states, chance right)."""
    head = (
        "| model | draws right | AUC: D | least sure cell | frame confidence | prior | D > T: accepts, right | "
        "and cells >= 0.9 | and cells >= 0.99 | and cells >= 0.999 | redraw among D's: states, right | among D's and cells >= 0.99 |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for path in sorted(folder.glob("*.json")):
        n = json.loads(path.read_text())["numbers"]
        d = n["validator_alone"]
        sure, redraw = n["validator_and_sure"], n["restricted_draw"]
        aucs = " | ".join(f"{n[k]['auc']:.3f}" for k in ("validator", "least_sure_cell", "frame_confidence", "prior"))
        lines.append(
            f"| {path.stem} | {n['draws_right']:.1%} | {aucs} | {accepted(d)} | {accepted(sure['0.9'])} | {accepted(sure['0.99'])} | "
            f"{accepted(sure['0.999']) if '0.999' in sure else '-'} | {redrawn(redraw['validator'])} | {redrawn(redraw['validator_and_sure_0.99'])} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", default=None)
    parser.add_argument("--online", action="store_true")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--at-step", type=int, default=None, help="--online: compare the curves up to this real step")
    parser.add_argument("--self-judgment", action="store_true", help="the table of benchmarks/self_judgment.py's results")
    args = parser.parse_args()
    if args.self_judgment:
        print(self_judgment_table(Path(args.results or SELF_JUDGMENT)))
    elif args.online:
        print(online_table(Path(args.results or ONLINE), args.seeds, args.at_step))
    else:
        print(table(Path(args.results or RESULTS)))


if __name__ == "__main__":
    main()
