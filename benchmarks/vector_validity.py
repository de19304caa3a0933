"""
Are the imagined rows of vector observations valid? DynaDQN at its defaults on classic control, the emulator (a
copy of the environment's state, ``ClassicControlEmulator``) stepping beside the learned model: the share of injected
imagined rows whose every step is within the vector tolerance of the emulator's (``FrameSpec.frames_match``: each
entry within 0.01 + 0.05 |true|, the tolerance the validator's notion of "real" uses); these games draw no random
numbers after the reset, so one draw is every draw. One JSON file per game and seed, with machine and commit, and
the learning curve: the greedy return of 10 episodes every ``--eval-every`` steps (a CartPole DQN's last evaluation
alone swings between about 20 and 500 from run to run, so the curve's mean is the number to compare).

    python benchmarks/vector_validity.py                          # CartPole-v1 and Acrobot-v1, 20k steps, seed 0
    python benchmarks/vector_validity.py --envs CartPole-v1 --steps 5000
    python benchmarks/vector_validity.py --envs CartPole-v1 --kwargs '{"model_class": "sampled"}' --tag sampled
    python benchmarks/vector_validity.py --table                  # the runs in the results folder as a table
"""

import argparse
import json
import sys
import time
from pathlib import Path

import torch as th
from machine import commit, describe_machine
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_dyna import DynaDQN

RESULTS = Path(__file__).resolve().parent / "results" / "vector_validity"


def share(values: list[float | None]) -> str:
    """The mean of fractions as a percentage; "-" where a run has none (no termination head: nothing to miss)."""
    return "-" if not values or any(v is None for v in values) else f"{sum(values) / len(values):.1%}"  # type: ignore[arg-type]


class Curve(BaseCallback):
    """The greedy return of 10 episodes on ``env`` every ``every`` steps, kept as ``points``."""

    def __init__(self, env, every: int) -> None:
        super().__init__()
        self.env, self.every, self.points = env, every, []

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            mean, _ = evaluate_policy(self.model, self.env, n_eval_episodes=10, deterministic=True)
            self.points.append({"step": self.num_timesteps, "mean": float(mean)})
        return True


def curve_mean(group: list[dict]) -> str:
    """The mean over seeds of each run's mean evaluation; "-" unless every run has a curve."""
    curves = [[point["mean"] for point in run.get("curve") or []] for run in group]
    return "-" if not all(curves) else f"{sum(sum(c) / len(c) for c in curves) / len(curves):.1f}"


def table(folder: Path) -> str:
    """One row per settings tag and environment: the seeds, the imagined rows, their validity (mean and range over
    seeds), the missed and false terminations, the greedy return after training and the curve's mean (over the
    seeds; "-" for runs from before curves were recorded)."""
    runs: dict[tuple[str, str], list[dict]] = {}
    for path in sorted(folder.glob("*.json")):
        run = json.loads(path.read_text())
        if run.get("finished"):
            tag = path.stem.split("__")[1] if path.stem.count("__") == 2 else "defaults"
            runs.setdefault((tag, run["env_id"]), []).append(run)
    lines = [
        "| tag | env | settings beside the defaults | seeds | imagined rows | valid | missed terminations | false terminations | greedy return | curve mean |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (tag, env_id), group in sorted(runs.items(), key=lambda item: (item[0][0] != "defaults", item[0])):
        planned = all(run["imagined"] > 0 for run in group)  # planning off (planning_horizon 0): the return alone
        valid = [run["injected_valid_fraction"] for run in group] if planned else []
        truth = [run["validator_truth"] for run in group] if planned else [{}]
        spread = f" [{min(valid):.1%}, {max(valid):.1%}]" if len(valid) > 1 else ""
        beside = {k: v for k, v in group[0]["settings"].items() if k != "ground_truth_metrics"}
        lines.append(
            f"| {tag} | {env_id} | `{json.dumps(beside)}` | {', '.join(str(run['seed']) for run in group)} | "
            f"{sum(run['imagined'] for run in group) / len(group):,.0f} | {share(valid)}{spread} | "
            f"{share([t.get('injected_missed_terminal_fraction') for t in truth])} | "
            f"{share([t.get('injected_false_terminal_fraction') for t in truth])} | "
            f"{', '.join(format(run['final_return'], '.1f') if 'final_return' in run else '-' for run in group)} | "
            f"{curve_mean(group)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["CartPole-v1", "Acrobot-v1"])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=2_000, help="steps between the curve's evaluations (0: the final one only)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default=str(RESULTS))
    parser.add_argument("--kwargs", default="{}", help="DynaDQN keyword arguments beside the defaults, as JSON")
    parser.add_argument("--tag", default="", help="a name for these settings in the file name (``<env>__<tag>__s<seed>.json``)")
    parser.add_argument("--table", action="store_true", help="print the results folder's runs as a table, run nothing")
    args = parser.parse_args()
    if args.table:
        print(table(Path(args.out)))
        return
    th.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    kwargs = json.loads(args.kwargs)
    code = commit()  # the commit whose code this process loaded, before anything can change the checkout
    for env_id in args.envs:
        started = time.time()
        model = DynaDQN("MlpPolicy", env_id, seed=args.seed, ground_truth_metrics=True, **kwargs)
        # the agent as it learns and as it ends: 10 greedy episodes on an environment of its own seed
        eval_env = make_vec_env(env_id, n_envs=1, seed=10_000 + args.seed)
        curve = Curve(eval_env, args.eval_every) if args.eval_every else None
        model.learn(args.steps, callback=curve)
        truth = model.diagnostics.validator_truth_totals
        mean_return, std_return = evaluate_policy(model, eval_env, n_eval_episodes=10, deterministic=True)
        result = {
            "env_id": env_id,
            "method": "dyna_validator_defaults",
            "seed": args.seed,
            "steps": args.steps,
            "settings": {"ground_truth_metrics": True, **kwargs},
            "imagined": model.n_imagined,
            "final_return": float(mean_return),
            "final_return_std": float(std_return),
            "curve": curve.points if curve else [],
            "injected_valid_fraction": truth["injected_exact_fraction"],  # exact within the tolerance = valid here
            "validator_truth": {k: (None if v != v else v) for k, v in truth.items()},
            "wall_s": round(time.time() - started, 1),
            "machine": describe_machine(),
            "commit": code,
            "command": " ".join(["python", *sys.argv]),
            "finished": True,
        }
        path = out / (f"{env_id}__{args.tag}__s{args.seed}.json" if args.tag else f"{env_id}__s{args.seed}.json")
        path.write_text(json.dumps(result, indent=1))
        print(
            f"{env_id} {args.tag}: {model.n_imagined} imagined rows, {truth['injected_exact_fraction']:.1%} valid, return {mean_return:.1f}; wrote {path}",
            flush=True,
        )


if __name__ == "__main__":
    main()
