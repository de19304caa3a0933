"""
What a finished grid run's networks do on real MinAtar states: the Q-network's values (an inflated Q is the mark
of imagined rows that bootstrap where the real episode ended) and, with a termination head, how many real
terminations it catches at several thresholds and how often it raises false alarms.

    python benchmarks/diagnose_run.py --runs Breakout__dqn_strong__s0 Breakout__dvs_x4_fixed__s0 [--steps 4000]

States come from random play in a fresh environment (seed 5, not a training seed). Writes
benchmarks/results/strong_minatar/diagnosis.json and .md.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch as th

from machine import describe_machine
from sb3_dyna import DynaDQN, make_minatar_env

RESULTS = Path(__file__).resolve().parent / "results" / "strong_minatar"
THRESHOLDS = (0.5, 0.3, 0.2, 0.1)


@th.inference_mode()
def diagnose(run: str, steps: int) -> dict:
    game = run.split("__")[0]
    env = make_minatar_env(f"MinAtar/{game}-v1", seed=5)
    model = DynaDQN.load(RESULTS / "models" / f"{run}.zip", env=env, device="cpu")
    rng = np.random.default_rng(0)
    obs = env.reset()
    q_values, probabilities, terminal = [], [], []
    head = getattr(model, "env_model", None) is not None and model.env_model.termination_head is not None
    for _ in range(steps):
        action = rng.integers(0, env.action_space.n, size=1)
        state = th.as_tensor(obs)
        q_values.append(model.q_net(state).numpy()[0])
        if head:
            prediction = model.env_model(model.frame_spec.to_float(state), th.zeros(1, 0), th.as_tensor(action))
            probabilities.append(float(th.sigmoid(prediction.termination[0])))
        obs, _, done, infos = env.step(action)
        terminal.append(bool(done[0]) and not infos[0].get("TimeLimit.truncated", False))
    q = np.array(q_values)
    result = {"run": run, "steps": steps, "q_mean": float(q.mean()), "q_max": float(q.max()), "q_min": float(q.min())}
    if head:
        p, t = np.array(probabilities), np.array(terminal)
        result["real_terminations"] = int(t.sum())
        result["termination_head"] = {
            str(threshold): {"recall": float((p > threshold)[t].mean()), "false_alarm_rate": float((p > threshold)[~t].mean())}
            for threshold in THRESHOLDS
        }
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", required=True, help="result names, e.g. Breakout__dqn_strong__s0")
    parser.add_argument("--steps", type=int, default=4000)
    args = parser.parse_args()
    th.set_num_threads(1)
    results = [diagnose(run, args.steps) for run in args.runs]
    command = "python benchmarks/" + " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])
    (RESULTS / "diagnosis.json").write_text(json.dumps({"command": command, "machine": describe_machine(), "runs": results}, indent=1))
    lines = [f"# Q-values and termination heads of finished runs, on {args.steps} random-play states\n", f"Command: `{command}`\n",
             "| run | Q mean | Q max | Q min | real terminations | head recall / false alarms at " + ", ".join(map(str, THRESHOLDS)) + " |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for r in results:
        head = r.get("termination_head")
        cells = ", ".join(f"{head[str(t)]['recall']:.2f} / {head[str(t)]['false_alarm_rate']:.3f}" for t in THRESHOLDS) if head else "no head"
        lines.append(f"| {r['run']} | {r['q_mean']:.2f} | {r['q_max']:.2f} | {r['q_min']:.2f} | {r.get('real_terminations', '–')} | {cells} |")
    (RESULTS / "diagnosis.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
