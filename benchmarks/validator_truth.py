"""
The validator against ground truth during real training runs (issue "the measuring stick", item 3): from the result
files of runs that logged ``validator_truth`` (``ground_truth_metrics``: each learned-model frame the validator scored
is judged against the emulator's own next frame), a table of the whole run and, per evaluation interval, the
learned model's exact share and the validator's precision and recall.

    python benchmarks/validator_truth.py                       # strong_minatar/ and pong_validator_truth/
    python benchmarks/validator_truth.py --results DIR [DIR ...] --method dyna_validator_strong

The result files keep running totals at each evaluation; an interval's figures are the differences of two totals,
so they say how the validator judged the frames of that stretch of training, not of the run so far.
Precision: the share of accepted frames that are right. Recall: the share of right frames accepted.
"""

import argparse
import json
from pathlib import Path

from machine import machines_line

HERE = Path(__file__).resolve().parent
DEFAULT_FOLDERS = ("strong_minatar", "pong_validator_truth")
COUNTS = ("judged", "correct", "accepted", "accepted_correct")


def rate(numerator: int, denominator: int) -> float | None:
    return numerator / denominator if denominator else None


def intervals(curve: list[dict]) -> list[dict]:
    """Per evaluation interval: the counts of that interval (differences of the running totals) and their rates."""
    rows, before = [], dict.fromkeys(COUNTS, 0)
    for point in curve:
        totals = point.get("validator_truth")
        if not totals:
            continue
        counts = {key: totals[key] - before[key] for key in COUNTS}
        before = {key: totals[key] for key in COUNTS}
        rows.append({"step": point["step"], **counts, "exact": rate(counts["correct"], counts["judged"]),
                     "precision": rate(counts["accepted_correct"], counts["accepted"]),
                     "recall": rate(counts["accepted_correct"], counts["correct"])})  # fmt: skip
    return rows


def fraction(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", nargs="+", default=[str(HERE / "results" / f) for f in DEFAULT_FOLDERS])
    parser.add_argument("--method", default="dyna_validator_strong", help="the runs to table (file name's method)")
    parser.add_argument("--out", default=str(HERE / "results" / "validator_truth"), help="writes OUT.md, OUT.json, OUT.png")
    args = parser.parse_args()
    runs = []
    for folder in args.results:
        for path in sorted(Path(folder).glob(f"*__{args.method}__s*.json")):
            run = json.loads(path.read_text())
            if run.get("finished") and run.get("validator_truth"):
                runs.append({**run, "folder": Path(folder).name, "intervals": intervals(run["curve"])})
    if not runs:
        parser.error(f"no finished {args.method} run with validator_truth under {args.results}")
    lines = [f"# The validator against ground truth during training ({args.method}, {len(runs)} runs)", "",
             "Whole run: frames the validator scored, the share the learned model drew exactly (MinAtar: equal; Atari: within",
             "the frame-loss tolerance), the validator's precision and recall, and the share of wrong frames it accepted.",
             "Then precision / recall per evaluation interval (the frames of that stretch only).", "",
             "| game | seed | steps | judged | exact | precision | recall | wrong accepted | precision / recall per interval |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for run in runs:
        truth = run["validator_truth"]
        wrong = truth["judged"] - truth["correct"]
        per_interval = "; ".join(f"{row['step'] // 1000}k {fraction(row['precision'])} / {fraction(row['recall'])}" for row in run["intervals"])
        lines.append(f"| {run['game']} | {run['seed']} | {run['steps']:,} | {truth['judged']:,} | {fraction(rate(truth['correct'], truth['judged']))} | "
                     f"{fraction(truth['precision'])} | {fraction(truth['recall'])} | {fraction(rate(truth['accepted'] - truth['accepted_correct'], wrong))} | "
                     f"{per_interval} |")  # fmt: skip

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4), sharex=True)
    for run in runs:
        steps = [row["step"] for row in run["intervals"]]
        for ax, key in zip(axes, ("exact", "precision", "recall")):
            values = [float("nan") if row[key] is None else row[key] for row in run["intervals"]]
            ax.plot(steps, values, marker=".", label=f"{run['game']} s{run['seed']}")
    for ax, title in zip(axes, ("model frames exact", "validator precision", "validator recall")):
        ax.set_title(f"{title}, per interval")
        ax.set_xlabel("real steps")
        ax.set_ylim(-0.02, 1.02)
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    out = Path(args.out)
    fig.savefig(out.with_suffix(".png"), dpi=100, bbox_inches="tight")
    plt.close(fig)
    lines += ["", f"![per interval]({out.with_suffix('.png').name})", "", f"Machines: {machines_line(runs)}",
              f"Runs from: {', '.join(sorted({run['folder'] for run in runs}))}; command: `python benchmarks/validator_truth.py`"]  # fmt: skip
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    summary = [{key: run[key] for key in ("game", "method", "seed", "steps", "validator_truth", "intervals", "folder")} for run in runs]
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
