"""
The tuning budget (issue "the measuring stick", item 1): an Optuna study of one method on one game, the same
budget for the strong DQN baseline and for Dyna-Validator, so that neither side of a comparison is the tuned one.

    python benchmarks/tune.py --method dqn_strong               # the baseline: learning rate, target update, epsilon decay
    python benchmarks/tune.py --method dyna_validator_strong    # the same budget for Dyna-Validator: K, T, planning frequency
    python benchmarks/tune.py --method dqn_strong --confirm 1 2 # the best trial and the defaults again on seeds 1 and 2
    python benchmarks/tune.py --method M & python benchmarks/tune.py --method M --join   # both cores, one study
    python benchmarks/tune.py --method dvs_x4_sure_lr4 --game SpaceInvaders
                                  # the learned model at the ceiling's working point: K, the calibrated rule's quantile, planning frequency

The budget: `--trials` trials (default 8) of `--steps` real steps (default 50k) on `--game` (default Breakout),
every trial on the same seed (common random numbers: trials differ by their settings only). Trial 0 is the
protocol's own settings (zoo_configs/dyna_dqn_strong.yml), so the study says whether tuning beats them at all.
The objective is the mean of the evaluation curve (greedy, every 10k steps, 10 episodes): the grid's
curve-mean, a sample-efficiency score rather than the last point alone.

The best of a few noisy trials beats trial 0 by chance alone (one seed per trial), so a result is adopted only if
the best settings also beat the defaults on every one of the fresh seeds (`--confirm`, each run at the same
budget). The first study (dqn_strong on Breakout) was judged by the mean gain over those seeds; its seeds split
(one worse, one better), and a split is not evidence, so the rule now asks for every seed. Every trial
writes a grid-format result file under trials/ as it goes; the study lives in an Optuna journal file, so an
interrupted study resumes (an unfinished trial is marked failed and replaced). The summary, `<game>__<method>.json`
and `.md`, lists every trial.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import torch as th
from machine import commit, describe_machine
from sample_efficiency import ROOT, SUITES, Evaluate, method_settings, protocol_of, write_atomic

from sb3_dyna import DynaDQN
from sb3_dyna.settings import LEGACY_NAMES, grouped, merged
from sb3_dyna.settings import default as declared_default

RESULTS = ROOT / "benchmarks" / "results" / "tuning"


def dqn_space(trial: optuna.Trial) -> dict:
    """The strong DQN's own knobs; every range holds the protocol's value (lr 2.5e-4, target 1k, decay over the budget)."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 5e-5, 1e-3, log=True),
        "target_update_interval": trial.suggest_categorical("target_update_interval", [250, 500, 1000, 2000, 4000]),
        "exploration_fraction": trial.suggest_categorical("exploration_fraction", [0.1, 0.25, 0.5, 1.0]),
    }


def dyna_validator_space(trial: optuna.Trial) -> dict:
    """Dyna-Validator's planning knobs: the horizon K, the validator threshold T, how often it plans."""
    return {
        "planning_horizon": trial.suggest_categorical("planning_horizon", [1, 2, 5, 10, 20]),
        "validator_threshold": trial.suggest_float("validator_threshold", 0.3, 0.9),
        "planning_freq": trial.suggest_categorical("planning_freq", [250, 500, 1000, 2000]),
    }


def dvs_x4_space(trial: optuna.Trial) -> dict:
    """
    The knobs of the learned model at the ceiling's working point (dvs_x4_sure_lr4): the horizon K, the share of
    held-out real frames the calibrated rule rejects, how often it plans (each round's imagined volume is fixed,
    so this sets the imagined-to-real ratio). Every range holds the method's value (K 10, quantile 0.1, every 250).
    """
    return {
        "planning_horizon": trial.suggest_categorical("planning_horizon", [1, 2, 5, 10]),
        "validator_real_quantile": trial.suggest_float("validator_real_quantile", 0.02, 0.5, log=True),
        "planning_freq": trial.suggest_categorical("planning_freq", [125, 250, 500, 1000]),
    }


# method -> (search space, the names of its settings; trial 0 takes their values from the protocol's config)
SPACES = {
    "dqn_strong": (dqn_space, ["learning_rate", "target_update_interval", "exploration_fraction"]),
    "dyna_validator_strong": (dyna_validator_space, ["planning_horizon", "validator_threshold", "planning_freq"]),
    "dvs_x4_sure_lr4": (dvs_x4_space, ["planning_horizon", "validator_real_quantile", "planning_freq"]),
    "dvs_x4_sure_lr4_1step": (dvs_x4_space, ["planning_horizon", "validator_real_quantile", "planning_freq"]),
}


def settings_of(game: str, method: str, suite: str) -> dict:
    return method_settings(SUITES[suite][1].format(game), method)


def protocol_values(game: str, method: str, suite: str, names: list[str]) -> dict:
    """The method's own values of the searched settings: its grid settings, else DynaDQN's defaults (trial 0)."""
    settings = settings_of(game, method, suite)
    values = {}
    for name in names:  # a searched name is flat (rl_zoo3's and Optuna's); the settings hold it in its group
        group, key = LEGACY_NAMES.get(name, (None, name))
        given = settings.get(group) or {} if group else settings
        values[name] = given[key] if key in given else declared_default(name)
    return values


def train_and_score(
    game: str, method: str, suite: str, seed: int, steps: int, eval_every: int, params: dict, path: Path, extra: dict
) -> float:
    """
    One run at the budget, its record written under `path` as it goes; returns the mean of its evaluation curve.
    A finished record at `path` is reused only if it ran these settings at this budget.
    """
    if path.exists():
        done = json.loads(path.read_text())
        same = all(done.get(key) == value for key, value in (("params", params), ("steps", steps), ("suite", suite), ("seed", seed)))
        if done.get("finished") and same:
            return float(np.mean([point["mean"] for point in done["curve"]]))
    _, env_pattern, policy, make_env = SUITES[suite]
    env_id = env_pattern.format(game)
    settings = merged(settings_of(game, method, suite), params)
    record = {
        "suite": suite,
        "protocol": protocol_of(method),
        "env_id": env_id,
        "game": game,
        "method": method,
        "seed": seed,
        "steps": steps,
        "settings": settings,
        "params": params,
        **extra,
        "machine": describe_machine(),
        "command": " ".join(["python", *sys.argv]),
        "commit": commit(),
        "started": time.time(),
        "curve": [],
        "finished": False,
    }
    train_kwargs = {"max_episode_steps": None} if suite == "minatar" else {}  # the grid's protocol (sample_efficiency.py)
    model = DynaDQN(policy, make_env(env_id, seed=seed, **train_kwargs), seed=seed, **grouped(settings))
    model.learn(steps, callback=Evaluate(make_env(env_id, seed=10_000 + seed), eval_every, 10, record, path))
    record.update(
        finished=True,
        wall_s=round(time.time() - record["started"], 1),
        q_updates=int(model._n_updates),
        imagined=int(getattr(model, "n_imagined", 0)),
    )
    write_atomic(path, record)
    return float(np.mean([point["mean"] for point in record["curve"]]))


def load_study(game: str, method: str, out: Path, seed: int, join: bool = False) -> optuna.Study:
    """
    :param join: another process runs this study now: its running trials are its own, not left by an interruption
    """
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(out / f"{game}__{method}.journal")))
    study = optuna.create_study(study_name=f"{game}__{method}", storage=storage, direction="maximize", load_if_exists=True)
    for trial in [] if join else study.get_trials(states=(optuna.trial.TrialState.RUNNING,)):  # left by an interrupted sitting
        study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
    # seeded by the sitting (and worker): a resumed study draws new settings, not those of the trials it already ran
    study.sampler = optuna.samplers.TPESampler(seed=seed + len(study.trials) + (1000 if join else 0))
    return study


def is_defaults(trial: optuna.trial.FrozenTrial) -> bool:
    """The trial that runs the protocol's settings (marked when queued; trial 0 in studies from before the mark)."""
    return bool(trial.user_attrs.get("defaults")) or (trial.number == 0 and "defaults" not in trial.user_attrs)


def summarise(study: optuna.Study, game: str, method: str, args, out: Path) -> dict:
    complete = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    trials = [{"number": t.number, "params": t.params, "value": t.value, "defaults": is_defaults(t)} for t in complete]
    default = next((t for t in trials if t["defaults"]), None)
    best = max(trials, key=lambda t: t["value"]) if trials else None
    summary = {
        "game": game,
        "method": method,
        "seed": args.seed,
        "steps": args.steps,
        "budget_trials": args.trials,
        "objective": f"mean of the greedy evaluation curve (every {args.eval_every:,} steps, 10 episodes)",
        "trials": trials,
        "default": default,
        "best": best,
        "machine": describe_machine(),
        "commit": commit(),
        "command": " ".join(["python", *sys.argv]),
        "finished": len(trials) >= args.trials,
    }
    # the defaults' confirmation runs, and the current best trial's (a later, better trial has none yet)
    confirmations = sorted(out.glob(f"confirm/{game}__{method}__default__s*.json"))
    if best is not None:
        confirmations += sorted(out.glob(f"confirm/{game}__{method}__best_t{best['number']}__s*.json"))
    if confirmations:
        runs = [json.loads(p.read_text()) for p in confirmations]
        scores = {}
        for run in (r for r in runs if r.get("finished")):
            scores.setdefault(run["which"], {})[run["seed"]] = float(np.mean([point["mean"] for point in run["curve"]]))
        summary["confirm"] = scores
        common = sorted(set(scores.get("best", {})) & set(scores.get("default", {})))
        if common and best and default:
            gain = float(np.mean([scores["best"][s] - scores["default"][s] for s in common]))
            better_everywhere = all(scores["best"][s] > scores["default"][s] for s in common)
            summary["adopt"] = bool(not best["defaults"] and better_everywhere)
            summary["confirm_gain"] = gain
    write_atomic(out / f"{game}__{method}.json", summary)
    lines = [
        f"# Tuning study: {method} on {game}",
        "",
        f"{len(trials)} of {args.trials} trials, {args.steps:,} real steps each, seed {args.seed}; "
        f"objective: {summary['objective']}. Trial 0 is the protocol's settings.",
        "",
        "| trial | " + " | ".join(SPACES[method][1]) + " | objective |",
        "|---|" + "---|" * (len(SPACES[method][1]) + 1),
    ]
    for t in sorted(trials, key=lambda t: -t["value"]):
        values = " | ".join(
            f"{t['params'][k]:.3g}" if isinstance(t["params"][k], float) else str(t["params"][k]) for k in SPACES[method][1]
        )
        lines.append(f"| {t['number']}{' (defaults)' if t['defaults'] else ''} | {values} | {t['value']:.2f} |")
    if "confirm" in summary:
        lines += [
            "",
            "Confirmation on fresh seeds (curve mean): "
            + "; ".join(
                f"{which} " + ", ".join(f"s{s} {v:.2f}" for s, v in sorted(d.items())) for which, d in sorted(summary["confirm"].items())
            ),
        ]
        if "adopt" in summary:
            gains = ", ".join(
                f"s{s} {summary['confirm']['best'][s] - summary['confirm']['default'][s]:+.2f}"
                for s in sorted(summary["confirm"]["best"])
                if s in summary["confirm"]["default"]
            )
            lines.append(
                f"Best minus defaults on the confirmation seeds: {gains} (mean {summary['confirm_gain']:+.2f}); "
                f"adopted (better on every seed): {'yes' if summary['adopt'] else 'no'}."
            )
    (out / f"{game}__{method}.md").write_text("\n".join(lines) + "\n")
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--method", choices=sorted(SPACES), required=True)
    parser.add_argument("--game", default="Breakout")
    parser.add_argument("--suite", choices=sorted(SUITES), default="minatar")
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument(
        "--confirm", nargs="*", type=int, default=None, metavar="SEED", help="rerun the best trial and the defaults on these seeds"
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--join",
        action="store_true",
        help="a second worker on the same study (the same journal, one core each): start the first without it",
    )
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    if args.game not in SUITES[args.suite][0]:
        parser.error(f"--game {args.game}: not in the {args.suite} suite; choose from {', '.join(SUITES[args.suite][0])}")
    th.set_num_threads(args.threads)
    out = Path(args.out)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    space, names = SPACES[args.method]
    study = load_study(args.game, args.method, out, args.seed, args.join)
    queued = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.WAITING)
    if not args.join and not any(is_defaults(t) for t in study.get_trials(states=queued)):  # first sitting, or its defaults run failed
        study.enqueue_trial(protocol_values(args.game, args.method, args.suite, names), user_attrs={"defaults": True})

    def objective(trial: optuna.Trial) -> float:
        params = space(trial)
        path = out / "trials" / f"{args.game}__{args.method}__t{trial.number}.json"
        return train_and_score(
            args.game, args.method, args.suite, args.seed, args.steps, args.eval_every, params, path, {"trial": trial.number}
        )

    # the budget counts every worker's trials, finished and running: each worker stops once it is spent
    counted = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.RUNNING)
    if len(study.get_trials(states=counted)) < args.trials:
        budget = optuna.study.MaxTrialsCallback(args.trials, states=counted)
        study.optimize(objective, callbacks=[lambda s, _: summarise(s, args.game, args.method, args, out), budget])
    summary = summarise(study, args.game, args.method, args, out)
    if args.confirm:
        (out / "confirm").mkdir(exist_ok=True)
        for seed in args.confirm:
            for which, params in (("default", summary["default"]["params"]), ("best", summary["best"]["params"])):
                if which == "best" and summary["best"]["defaults"]:
                    continue  # the defaults won the study: nothing to confirm
                name = "default" if which == "default" else f"best_t{summary['best']['number']}"
                path = out / "confirm" / f"{args.game}__{args.method}__{name}__s{seed}.json"
                train_and_score(args.game, args.method, args.suite, seed, args.steps, args.eval_every, params, path, {"which": which})
        summary = summarise(study, args.game, args.method, args, out)
    print(json.dumps({k: summary.get(k) for k in ("default", "best", "confirm", "adopt")}, indent=1))


if __name__ == "__main__":
    main()
