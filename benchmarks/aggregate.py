"""
Tables, learning curves and rliable aggregates from the sample-efficiency grid's result files.

    python benchmarks/aggregate.py [--results benchmarks/results/sample_efficiency]
    python benchmarks/aggregate.py --protocol strong     # the measuring stick: benchmarks/results/strong_minatar

Per game and method: mean final return over seeds with a 95% bootstrap interval. Across games (rliable,
Agarwal et al. 2021): interquartile mean of normalised final returns with stratified bootstrap intervals,
and the probability of improvement of Dyna-Validator (and of each ablation, `dyna_validator_*`) over each
baseline. Normalisation: (return - random) / (final return of dqn_sa - random), the random score measured
here over 100 episodes. With `--protocol strong` the normaliser is dqn_strong, every planning method (`dyna_*`)
is compared with every other method, and the tables give the fraction of the ceiling's gain over dqn_strong
(the ceiling's IQM minus 1) that each rung keeps, per planning budget: `dyna_emulator` is the ceiling of the
methods at the protocol's budget, `dyna_emulator_x4` that of the methods at four times the imagined data (read
from each run's settings: planning every 250 steps, one extra Q-update per 4 imagined transitions; an
update-matched control at the budget of the method it matches). A last table checks the final grid's goal for
`dyna_validator_tuned` (`GOAL`). The published strong tables show Dyna-Validator at the paper's settings
(`dyna_validator` of the paper grid) beside them as `dyna_validator_paper` (`BESIDE`; not with `--results`).
A game enters the aggregate only where dqn_sa learned: its mean final return beats random play by at least
LEARNED_MARGIN points. Elsewhere the denominator is near zero and a normalised score means nothing
(MinAtar Seaquest at 100k steps: dqn_sa 0.1, random 0.1).
"""

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from machine import machines_line
from methods import UPDATE_MATCHED, X4_BUDGET
from rliable import library as rly
from rliable import metrics

from sb3_dyna import make_minatar_env

HERE = Path(__file__).resolve().parent
LEARNED_MARGIN = 1.0  # points above random play that the normaliser must reach on a game
BOOTSTRAP_REPS = 2000  # resamples per interval in the published tables; tests pass fewer (--reps) to stay quick
# protocol -> (default results folder, normaliser, method that must have run on a game, prefix of the compared methods)
PROTOCOLS = {
    "paper": ("sample_efficiency", "dqn_sa", "dyna_validator", "dyna_validator"),
    "strong": ("strong_minatar", "dqn_strong", "dqn_strong", "dyna_"),
}
# the ceilings: the emulator planner at the protocol's budget, and at four times its imagined data (planning every
# 250 real steps, one extra Q-update per 4 imagined transitions); a method's budget is read from its settings
CEILINGS = {"dyna_emulator": "protocol", "dyna_emulator_x4": "x4"}
# runs of another protocol shown beside a protocol's own, under a name of their own: (folder, method, shown as)
BESIDE = {"strong": [("sample_efficiency", "dyna_validator", "dyna_validator_paper")], "paper": []}
# the final grid of the issue "make imagined experience pay": the method, its update-matched control, its ceiling
GOAL = ("dyna_validator_tuned", "dqn_strong_validator_tuned_updates", "dyna_emulator_x4")
# the methods each game's learning-curve figure shows (None: every method of the folder); the strong grid holds dozens
# of screening ablations, and a figure of all of them shows none; --curve-methods picks others
CURVE_METHODS = {
    "strong": (
        "dqn_strong",
        "dqn_strong_updates",
        "dyna_emulator",
        "dyna_truth",
        "dyna_validator_strong",
        "dyna_emulator_x4",
        "dyna_validator_tuned",
        "dqn_strong_validator_tuned_updates",
        "dyna_validator_paper",
    ),
    "paper": None,
}
# below this gain over the strong DQN (return points) the ceiling gained nothing a share could be a fraction of
MIN_CEILING_GAIN = 0.1


def planning_budget(runs: list[dict]) -> dict[str, str]:
    """
    Each method's planning budget, ``"x4"`` or ``"protocol"``, from its runs' settings; an update-matched control
    (``sample_efficiency.UPDATE_MATCHED``) takes the budget of the method whose Q-updates it matches, and a method
    that does not plan counts at the protocol's.
    """
    own = {}
    for r in runs:
        settings = r["settings"]
        x4 = settings.get("planning_horizon", 0) > 0 and all(settings.get(key) == value for key, value in X4_BUDGET.items())
        own[r["method"]] = "x4" if x4 else "protocol"
    return {method: own.get(UPDATE_MATCHED.get(method), budget) for method, budget in own.items()}


def goal_check(final, normaliser, iqm, poi, poi_ci, ceilings) -> dict[str, tuple[str, bool]]:
    """
    The goal of the final grid, measured: ``GOAL``'s method above ``normaliser`` on at least 3 of the games both ran
    (mean final return over their common seeds), IQM at least 1.2x the normaliser's, probability of improvement over
    its update-matched control above 0.5 with the whole 95% interval above 0.5, and at least half the ceiling's gain
    over the normaliser kept.

    :return: goal -> (what was measured, whether it is met)
    """
    method, control, ceiling = GOAL
    wins, games = [], []
    for game in sorted(final):
        values = final[game]
        common = sorted(set(values.get(method, {})) & set(values.get(normaliser, {})))
        if not common:
            continue
        games.append(game)
        if np.mean([values[method][s] for s in common]) > np.mean([values[normaliser][s] for s in common]):
            wins.append(game)
    goal = {
        f"above {normaliser} on >= 3 of 5 games (final return)": (
            f"{len(wins)} of {len(games)}: {wins}",
            len(wins) >= 3 and len(games) >= 5,
        )
    }
    ratio = float(iqm[method][0]) / float(iqm[normaliser][0])
    goal[f"IQM >= 1.2x {normaliser}'s"] = (f"{float(iqm[method][0]):.3f} / {float(iqm[normaliser][0]):.3f} = {ratio:.2f}x", ratio >= 1.2)
    key = f"{method} vs {control}"
    if key in poi:
        estimate, (low, high) = float(np.ravel(poi[key])[0]), np.ravel(poi_ci[key])[:2]
        goal[f"P(improvement) over {control} > 0.5, interval above 0.5"] = (
            f"{estimate:.2f} [{low:.2f}, {high:.2f}]",
            estimate > 0.5 and low > 0.5,
        )
    else:
        goal[f"P(improvement) over {control} > 0.5, interval above 0.5"] = (f"{control} has not run on every aggregated game", False)
    kept = ceilings.get(ceiling, {}).get("gain_kept", {}).get(method)
    gain = ceilings.get(ceiling, {}).get("gain")
    goal[f"at least half of {ceiling}'s gain kept"] = (
        (f"{kept:.2f} of IQM {gain:+.3f}", kept >= 0.5) if kept is not None else (f"no gain to keep ({ceiling} IQM gain {gain})", False)
    )
    return goal


def random_score(game: str, episodes: int = 100) -> float:
    env = make_minatar_env(f"MinAtar/{game}-v1", seed=123)
    env.action_space.seed(123)
    returns, total = [], 0.0
    env.reset()
    while len(returns) < episodes:
        _, reward, done, _ = env.step(np.array([env.action_space.sample()]))
        total += float(reward[0])
        if done[0]:
            returns.append(total)
            total = 0.0
    return float(np.mean(returns))


def bootstrap(scores: dict, statistic, seed: int, reps: int = BOOTSTRAP_REPS) -> tuple[dict, dict]:
    """rliable's point and interval estimates, one key at a time from the same seed: rliable's StratifiedBootstrap
    draws its resamples from NumPy's global RNG (it ignores random_state), so seeding it per key makes each
    interval reproducible byte for byte and independent of which other methods are in the folder."""
    points, intervals = {}, {}
    for key, value in scores.items():
        np.random.seed(seed)
        point, ci = rly.get_interval_estimates({key: value}, statistic, reps=reps)
        points[key], intervals[key] = point[key], ci[key]
    return points, intervals


def interval(values: np.ndarray, seed: int, reps: int = BOOTSTRAP_REPS) -> tuple[float, float, float]:
    scores, cis = bootstrap({"x": values.reshape(-1, 1)}, lambda x: np.array([np.mean(x)]), seed, reps)
    return float(scores["x"][0]), float(cis["x"][0, 0]), float(cis["x"][1, 0])


def method_table(methods: list[str], games: list[str], cell) -> list[str]:
    """A markdown table with a row per method and a column per game (a grid has many more methods than games)."""
    return [
        "| method | " + " | ".join(games) + " |",
        "|---|" + "---|" * len(games),
        *("| " + method + " | " + " | ".join(cell(game, method) for game in games) + " |" for method in methods),
    ]


def main() -> None:  # noqa: C901 (one report written top to bottom: its tables in the order they print)
    parser = argparse.ArgumentParser()
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="paper")
    parser.add_argument("--results", default=None, help="default: the protocol's folder under benchmarks/results")
    parser.add_argument("--bootstrap-seed", type=int, default=0)
    parser.add_argument(
        "--reps", type=int, default=BOOTSTRAP_REPS, help="bootstrap resamples per interval (the published tables: the default)"
    )
    parser.add_argument(
        "--curve-methods",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="the methods of the learning-curve figures (default: the protocol's CURVE_METHODS)",
    )
    args = parser.parse_args()
    if args.reps < 1:
        parser.error(f"--reps {args.reps}: the number of bootstrap resamples must be a positive integer")
    default_folder, normaliser, required, compared = PROTOCOLS[args.protocol]
    folder = Path(args.results or HERE / "results" / default_folder)
    # per-run result files only (they name their method): the folder also holds summary.json and diagnosis.json
    runs = [r for r in (json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))) if "method" in r]
    if not args.results:  # the published tables: Dyna-Validator at the paper's settings beside the strong protocol's runs
        for other, method, shown_as in BESIDE[args.protocol]:
            runs += [
                {**r, "method": shown_as}
                for r in (json.loads(p.read_text()) for p in sorted((HERE / "results" / other).glob(f"*__{method}__s*.json")))
            ]
    finished = [r for r in runs if r.get("finished")]
    final = defaultdict(dict)  # game -> method -> seed -> final return
    for r in finished:
        final[r["game"]].setdefault(r["method"], {})[r["seed"]] = r["curve"][-1]["mean"]
    games = sorted(final)
    methods = sorted({m for g in games for m in final[g]})
    unknown = sorted(set(args.curve_methods or ()) - set(methods))
    if unknown:
        parser.error(f"--curve-methods {' '.join(unknown)}: no finished run of that method here; the methods are {', '.join(methods)}")
    title = "the strong DQN protocol" if args.protocol == "strong" else "the paper's settings"
    lines = [
        f"# Sample efficiency on MinAtar, {title} ({len(finished)} finished runs of {len(runs)} started)",
        "",
        "Final greedy evaluation return, mean over seeds [95% bootstrap interval] (n = seeds).",
        "",
    ]

    def final_cell(game: str, method: str) -> str:
        values = np.array(list(final[game].get(method, {}).values()))
        if len(values) == 0:
            return "–"
        if len(values) == 1:
            return f"{values[0]:.2f} (n=1)"
        mean, low, high = interval(values, args.bootstrap_seed, args.reps)
        return f"{mean:.2f} [{low:.2f}, {high:.2f}] (n={len(values)})"

    def cost_cell(game: str, method: str) -> str:
        group = [r for r in finished if r["game"] == game and r["method"] == method]
        return " / ".join(f"{np.mean([r[key] for r in group]):.0f}" for key in ("imagined", "q_updates", "wall_s")) if group else "–"

    # sample efficiency over the whole run: the mean of every evaluation (area under the learning curve)
    area = defaultdict(dict)  # game -> method -> seed -> mean evaluation return over the curve
    for r in finished:
        area[r["game"]].setdefault(r["method"], {})[r["seed"]] = float(np.mean([p["mean"] for p in r["curve"]]))

    def area_cell(game: str, method: str) -> str:
        return f"{np.mean(list(area[game][method].values())):.2f} (n={len(area[game][method])})" if area[game].get(method) else "–"

    lines += method_table(methods, games, final_cell)
    lines += ["", "Imagined transitions injected / Q-updates / wall-clock seconds per run, mean over seeds:", ""]
    lines += method_table(methods, games, cost_cell)
    lines += ["", "Mean evaluation return over the whole curve (area under it, all evaluations weighted alike), mean over seeds:", ""]
    lines += method_table(methods, games, area_cell)
    summary = {"games": games, "methods": methods, "final": final, "area": area}
    budget = planning_budget(finished)
    if args.protocol == "strong":
        # per game, on the seeds where both ran: each ceiling's gain over the strong DQN and the share each of its
        # budget's rungs keeps
        for ceiling, ceiling_budget in CEILINGS.items():
            rows = []
            for game in games:
                for measure, values in (("final", final[game]), ("area", area[game])):
                    if not (values.get(normaliser) and values.get(ceiling)):
                        continue
                    seeds = sorted(set(values[normaliser]) & set(values[ceiling]))
                    base = float(np.mean([values[normaliser][s] for s in seeds]))
                    gain = float(np.mean([values[ceiling][s] for s in seeds])) - base
                    kept = []
                    for m in methods:
                        common = sorted(set(values.get(m, {})) & set(seeds))
                        if m in (normaliser, ceiling) or budget[m] != ceiling_budget or not common:
                            continue
                        rung_gain = float(np.mean([values[m][s] - values[normaliser][s] for s in common]))
                        # the share of the ceiling's gain on the same seeds, where the ceiling clearly gained at all
                        ceiling_gain = float(np.mean([values[ceiling][s] - values[normaliser][s] for s in common]))
                        share = (
                            f" ({rung_gain / ceiling_gain:.2f} of the ceiling's {ceiling_gain:+.2f})"
                            if ceiling_gain >= MIN_CEILING_GAIN
                            else ""
                        )
                        kept.append(f"{m} {rung_gain:+.2f}{share} [seeds {common}]")
                    rows.append(f"| {game} | {measure} | {seeds} | {base:.2f} | {gain:+.2f} | " + ("; ".join(kept) or "–") + " |")
            if rows:
                lines += [
                    "",
                    f"Per game, on the seeds both ran: {normaliser}'s return, the ceiling's ({ceiling}) gain over it, and each "
                    "method at its budget's gain over it on its own common seeds (final return, and the mean over the curve):",
                    "",
                    f"| game | measure | seeds | {normaliser} | ceiling gain | gain of the others |",
                    "|---|---|---|---|---|---|",
                    *rows,
                ]

    # rliable aggregates over the games where both the normaliser (dqn_sa) and the required method (dyna_validator)
    # finished and the normaliser learned; each method with the seeds it has on every one of them (run counts may
    # differ per method)
    candidates = [g for g in games if final[g].get(normaliser) and final[g].get(required)]
    randoms = {g: random_score(g) for g in candidates}
    dqn_final = {g: float(np.mean(list(final[g][normaliser].values()))) for g in candidates}
    agg_games = [g for g in candidates if dqn_final[g] - randoms[g] >= LEARNED_MARGIN]
    unlearned = [g for g in candidates if g not in agg_games]
    method_seeds = {m: sorted(set.intersection(*[set(final[g].get(m, {})) for g in agg_games])) for m in methods} if agg_games else {}
    methods_with_runs = [m for m in methods if method_seeds.get(m)]
    if unlearned:
        lines += [
            "",
            f"Left out of the aggregate, since {normaliser} did not beat random play by {LEARNED_MARGIN} point there: "
            + ", ".join(f"{g} ({normaliser} {dqn_final[g]:.2f}, random {randoms[g]:.2f})" for g in unlearned)
            + ".",
        ]
    if agg_games:
        randoms = {g: randoms[g] for g in agg_games}
        normalised = {
            m: np.array([[(final[g][m][s] - randoms[g]) / (dqn_final[g] - randoms[g]) for g in agg_games] for s in method_seeds[m]])
            for m in methods_with_runs
        }
        seeds = {m: method_seeds[m] for m in methods_with_runs}
        iqm, iqm_ci = bootstrap(normalised, lambda x: np.array([metrics.aggregate_iqm(x)]), args.bootstrap_seed, args.reps)
        # each compared method (paper: Dyna-Validator and its ablations such as dyna_validator_t05; strong: every
        # planning method) against every method it has not yet been compared with
        variants = [m for m in methods_with_runs if m.startswith(compared)]
        pairs = {
            f"{variant} vs {other}": (normalised[variant], normalised[other])
            for i, variant in enumerate(variants)
            for other in methods_with_runs
            if other not in variants[: i + 1]
        }
        poi, poi_ci = bootstrap(pairs, metrics.probability_of_improvement, args.bootstrap_seed, args.reps)
        lines += [
            "",
            f"Aggregate over {len(agg_games)} game(s) {agg_games}, seeds per method {seeds}; random scores {randoms}.",
            "",
            "| method | IQM of normalised return [95% stratified bootstrap] |",
            "|---|---|",
        ]
        # with one seed per game the stratified bootstrap has nothing to resample: no interval is shown
        ci = {
            m: f"[{iqm_ci[m][0, 0]:.3f}, {iqm_ci[m][1, 0]:.3f}]" if len(seeds[m]) > 1 else "(1 seed: no interval)"
            for m in methods_with_runs
        }
        lines += [f"| {m} | {iqm[m][0]:.3f} {ci[m]} |" for m in methods_with_runs]
        for ceiling, ceiling_budget in CEILINGS.items():
            if args.protocol != "strong" or ceiling not in iqm:
                continue
            # the ceiling's gain over the strong DQN (normalised: IQM - 1) and the share of it each rung keeps
            gain = float(iqm[ceiling][0]) - 1.0
            lines += ["", f"Gain of the ceiling ({ceiling}) over {normaliser}: IQM {gain:+.3f}."]
            kept = (
                {
                    m: (float(iqm[m][0]) - 1.0) / gain
                    for m in methods_with_runs
                    if m not in (normaliser, ceiling) and budget[m] == ceiling_budget
                }
                if gain > 0
                else {}
            )
            if gain <= 0:
                lines += ["The ceiling did not beat the strong DQN: there is no gain for the rungs to keep."]
            elif kept:
                lines += ["", "| method | fraction of the ceiling's gain kept |", "|---|---|"]
                lines += [f"| {m} | {fraction:.2f} |" for m, fraction in kept.items()]
            summary.setdefault("ceilings", {})[ceiling] = {"gain": gain, "gain_kept": kept}
            if ceiling == "dyna_emulator":  # the protocol's own budget, read by name since the first grid
                summary["ceiling_gain"], summary["gain_kept"] = gain, kept
        if poi:
            lines += ["", "| comparison | probability of improvement [95% CI] |", "|---|---|"]
            for key in poi:  # rliable returns a scalar estimate and a (2,) interval per pair
                estimate, (low, high) = float(np.ravel(poi[key])[0]), np.ravel(poi_ci[key])[:2]
                single = min(len(seeds[m]) for m in key.split(" vs ")) < 2
                lines.append(f"| {key} | {estimate:.2f} " + ("(1 seed: no interval)" if single else f"[{low:.2f}, {high:.2f}]") + " |")
        summary.update(random=randoms, seeds=seeds, left_out=unlearned, iqm={m: float(iqm[m][0]) for m in methods_with_runs})
        if args.protocol == "strong" and GOAL[0] in iqm:
            goal = goal_check(final, normaliser, iqm, poi, poi_ci, summary.get("ceilings", {}))
            lines += [
                "",
                f'The final grid\'s goal (issue "make imagined experience pay"), {GOAL[0]} against {normaliser}, its '
                f"update-matched control {GOAL[1]} and the ceiling {GOAL[2]}:",
                "",
                "| goal | measured | met |",
                "|---|---|---|",
            ]
            lines += [f"| {name} | {measured} | {'yes' if met else 'no'} |" for name, (measured, met) in goal.items()]
            summary["goal"] = {name: {"measured": measured, "met": met} for name, (measured, met) in goal.items()}
    # learning curves
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = args.curve_methods or CURVE_METHODS[args.protocol]
    curve_methods = [m for m in methods if shown is None or m in shown]
    if len(curve_methods) < len(methods):
        lines += ["", f"The learning curves show {', '.join(curve_methods)} (`--curve-methods` shows others)."]
    for game in games:
        fig, ax = plt.subplots(figsize=(8, 4))
        for method in curve_methods:
            curves = [r["curve"] for r in finished if r["game"] == game and r["method"] == method]
            if not curves:
                continue
            steps = [p["step"] for p in curves[0]]
            values = np.array([[p["mean"] for p in c][: len(steps)] for c in curves])
            ax.plot(steps, values.mean(0), label=f"{method} (n={len(curves)})")
            ax.fill_between(steps, values.min(0), values.max(0), alpha=0.15)
        ax.set_xlabel("real steps")
        ax.set_ylabel("greedy evaluation return")
        ax.set_title(f"MinAtar {game}, {title}")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the axes, never over a curve
        fig.tight_layout()
        fig.savefig(folder / f"curve_{game}.png", dpi=100, bbox_inches="tight")  # with the legend beside the axes
        plt.close(fig)
        lines.append(f"\n![{game}](curve_{game}.png)")
    lines += [
        "",
        f"Machines: {machines_line(finished)}",
        f"Command: `python benchmarks/sample_efficiency.py --protocol {args.protocol}` then "
        f"`python benchmarks/aggregate.py --protocol {args.protocol} --bootstrap-seed {args.bootstrap_seed}"
        + (f" --reps {args.reps}" if args.reps != BOOTSTRAP_REPS else "")
        + "`",
    ]
    (folder / "summary.md").write_text("\n".join(lines) + "\n")
    (folder / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
