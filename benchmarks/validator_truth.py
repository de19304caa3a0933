"""
The validator against ground truth during real training runs (issue "the measuring stick", item 3): from the result
files of runs that logged ``validator_truth`` (``ground_truth_metrics``: each learned-model frame the validator scored
is judged against the emulator's own next frame), a table of the whole run and, per evaluation interval, the share
of the learned model's frames that were right and the validator's precision and recall.

    python benchmarks/validator_truth.py                       # strong_minatar/ and pong_validator_truth/
    python benchmarks/validator_truth.py --results DIR [DIR ...] --method dyna_validator_strong

The result files keep running totals at each evaluation; an interval's figures are the differences of two totals,
so they say how the validator judged the frames of that stretch of training, not of the run so far; planning rounds
after the last evaluation form a last interval of their own. The definitions are ``GroundTruthCounts``' (planner.py):
a frame is *right* when it and every earlier frame of its rollout match the emulator's (MinAtar: equal; Atari: every
pixel within the frame loss's tolerance) and the real episode has not ended before it; *accepted* is the validator's
verdict, D > T. Precision: the share of accepted frames that are right. Recall: the share of right frames accepted.
Each rate is printed with its denominator, and the figure leaves out rates over fewer than ``MIN_FIGURE_COUNT`` frames.
"""

import argparse
import json
import sys
from pathlib import Path

from machine import machines_line

HERE = Path(__file__).resolve().parent
DEFAULT_FOLDERS = ("strong_minatar", "pong_validator_truth")
COUNTS = ("judged", "correct", "accepted", "accepted_correct")
MIN_FIGURE_COUNT = 20  # a rate over fewer frames is noise in the figure (the table shows it with its count)


def rate(numerator: int, denominator: int) -> float | None:
    return numerator / denominator if denominator else None


def intervals(curve: list[dict], run_totals: dict | None = None) -> list[dict]:
    """
    Per evaluation interval: the counts of that interval (differences of the running totals) and their rates.

    :param curve: the run's evaluations, each with the running ``validator_truth`` totals (none before planning)
    :param run_totals: the run's final totals; where planning rounds came after the last evaluation, they form a last
        interval (``after_last_evaluation``)
    """
    points = [(point["step"], point["validator_truth"], False) for point in curve if point.get("validator_truth")]
    if run_totals and (not points or any(run_totals[key] != points[-1][1][key] for key in COUNTS)):
        points.append((points[-1][0] if points else 0, run_totals, True))
    rows, before = [], dict.fromkeys(COUNTS, 0)
    for step, totals, after in points:
        counts = {key: totals[key] - before[key] for key in COUNTS}
        before = {key: totals[key] for key in COUNTS}
        rows.append(
            {
                "step": step,
                "after_last_evaluation": after,
                **counts,
                "right": rate(counts["correct"], counts["judged"]),
                "precision": rate(counts["accepted_correct"], counts["accepted"]),
                "recall": rate(counts["accepted_correct"], counts["correct"]),
            }
        )
    return rows


def fraction(value: float | None, count: int | None = None) -> str:
    """A rate to two places, with the count it is a share of; "–" where there was nothing to divide."""
    if value is None:
        return "–"
    return f"{value:.2f}" + ("" if count is None else f" ({count:,})")


def interval_cell(rows: list[dict]) -> str:
    """Precision (of the accepted frames) / recall (of the right frames) per interval, labelled by where it ends."""
    labels = [f"{row['step'] // 1000}k+" if row["after_last_evaluation"] else f"–{row['step'] // 1000}k" for row in rows]
    cells = [
        f"{label} {fraction(row['precision'], row['accepted'])} / {fraction(row['recall'], row['correct'])}"
        for label, row in zip(labels, rows, strict=True)
    ]
    return "; ".join(cells) or "–"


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
            if run.get("finished") and run.get("validator_truth"):  # a run still going has no final totals yet
                runs.append({**run, "folder": Path(folder).name, "intervals": intervals(run["curve"], run["validator_truth"])})
    if not runs:
        parser.error(f"no finished {args.method} run with validator_truth under {args.results}")
    lines = [
        f"# The validator against ground truth during training ({args.method}, {len(runs)} runs)",
        "",
        "Whole run: the frames the validator scored, the share of them the learned model drew right (it and every",
        "earlier frame of its rollout match the emulator's: MinAtar equal, Atari within the frame loss's tolerance),",
        "the validator's precision and recall (D > T), and the share of the wrong frames it accepted. Then precision /",
        "recall per evaluation interval (the frames of that stretch only; in brackets the accepted and the right frames",
        "they are shares of; `k+`: planning after the last evaluation).",
        "",
        "| game | seed | steps | judged | right | precision | recall | wrong accepted | precision / recall per interval |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        truth = run["validator_truth"]
        # computed from the counts: the runs' own wrong_accepted_fraction is missing from files older than the field
        wrong_accepted = rate(truth["accepted"] - truth["accepted_correct"], truth["judged"] - truth["correct"])
        lines.append(
            f"| {run['game']} | {run['seed']} | {run['steps']:,} | {truth['judged']:,} | {fraction(rate(truth['correct'], truth['judged']))} | "
            f"{fraction(truth['precision'])} | {fraction(truth['recall'])} | {fraction(wrong_accepted)} | "
            f"{interval_cell(run['intervals'])} |"
        )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4), sharex=True)
    for run in runs:
        rows = [row for row in run["intervals"] if not row["after_last_evaluation"]]
        for ax, (key, count) in zip(axes, (("right", "judged"), ("precision", "accepted"), ("recall", "correct")), strict=True):
            values = [float("nan") if row[key] is None or row[count] < MIN_FIGURE_COUNT else row[key] for row in rows]
            ax.plot([row["step"] for row in rows], values, marker=".", label=f"{run['game']} s{run['seed']}")
    for ax, title in zip(axes, ("learned model's frames right", "validator precision", "validator recall"), strict=True):
        ax.set_title(f"{title}, per interval")
        ax.set_xlabel("real steps (end of the interval)")
        ax.set_ylim(-0.02, 1.02)
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    out = Path(args.out)
    fig.savefig(out.with_suffix(".png"), dpi=100, bbox_inches="tight")
    plt.close(fig)
    command = " ".join(["python benchmarks/validator_truth.py", *sys.argv[1:]])
    lines += [
        "",
        f"![per interval]({out.with_suffix('.png').name})",
        "",
        f"The figure leaves out rates over fewer than {MIN_FIGURE_COUNT} frames.",
        "",
        f"Machines: {machines_line(runs)}",
        f"Runs from: {', '.join(sorted({run['folder'] for run in runs}))}; command: `{command}`",
    ]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    summary = [{key: run[key] for key in ("game", "method", "seed", "steps", "validator_truth", "intervals", "folder")} for run in runs]
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
