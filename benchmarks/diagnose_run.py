"""
What a finished grid run's networks do on real MinAtar states: the Q-network's values (an inflated Q is the mark
of imagined rows that bootstrap where the real episode ended) and, with a termination head, how many real
terminations it catches at several thresholds and how often it raises false alarms; with a learned model, its
one-step predictions by the real step's outcome (scored, nothing, the episode ended): how often the frame is exact
and how often the whole transition is (frame, reward class, termination), the row a perfect validator lets in.

    python benchmarks/diagnose_run.py --runs Breakout__dqn_strong__s0 Breakout__dvs_x4_fixed__s0 [--steps 4000]
    python benchmarks/diagnose_run.py --runs SpaceInvaders__dyna_truth_x4_transition_k2__s0 --name diagnosis_SpaceInvaders

States come from random play in a fresh environment (seed 5, not a training seed). Writes
benchmarks/results/strong_minatar/<name>.json and .md (name: diagnosis).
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
    learned = getattr(model, "env_model", None) is not None
    head = learned and model.env_model.termination_head is not None
    outcomes: dict[str, list[int]] = {}  # real outcome -> [steps, frame exact, whole transition right]
    for _ in range(steps):
        action = rng.integers(0, env.action_space.n, size=1)
        state = th.as_tensor(obs)
        q_values.append(model.q_net(state).numpy()[0])
        if head:
            prediction = model.env_model(model.frame_spec.to_float(state), th.zeros(1, 0), th.as_tensor(action))
            probabilities.append(float(th.sigmoid(prediction.termination[0])))
        if learned:
            step = model.env_model.step(model.env_model.start(state, th.zeros(1, 0)), th.as_tensor(action))
        obs, reward, done, infos = env.step(action)
        terminal.append(bool(done[0]) and not infos[0].get("TimeLimit.truncated", False))
        if learned:
            true_next = infos[0]["terminal_observation"][None] if done[0] else obs
            exact = bool(model.frame_spec.frames_match(step.frame, th.as_tensor(true_next))[0])
            clipped = float(np.clip(reward[0], -1.0, 1.0))
            whole = exact and abs(float(step.reward[0]) - clipped) < 0.5 and bool(step.terminated[0]) == terminal[-1]
            tally = outcomes.setdefault("terminal" if terminal[-1] else "scored" if clipped != 0 else "nothing", [0, 0, 0])
            tally[0], tally[1], tally[2] = tally[0] + 1, tally[1] + exact, tally[2] + whole
    q = np.array(q_values)
    result = {"run": run, "steps": steps, "q_mean": float(q.mean()), "q_max": float(q.max()), "q_min": float(q.min())}
    if head:
        p, t = np.array(probabilities), np.array(terminal)
        result["real_terminations"] = int(t.sum())
        result["termination_head"] = {
            str(threshold): {"recall": float((p > threshold)[t].mean()), "false_alarm_rate": float((p > threshold)[~t].mean())}
            for threshold in THRESHOLDS
        }
    if learned:
        result["one_step_by_outcome"] = {
            outcome: {"steps": n, "frame_exact": exact / n, "transition_right": whole / n}
            for outcome, (n, exact, whole) in sorted(outcomes.items())
        }
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", required=True, help="result names, e.g. Breakout__dqn_strong__s0")
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--name", default="diagnosis", help="the result files' name in results/strong_minatar/")
    args = parser.parse_args()
    th.set_num_threads(1)
    results = [diagnose(run, args.steps) for run in args.runs]
    command = "python benchmarks/" + " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])
    (RESULTS / f"{args.name}.json").write_text(json.dumps({"command": command, "machine": describe_machine(), "runs": results}, indent=1))
    lines = [
        f"# Q-values and termination heads of finished runs, on {args.steps} random-play states\n",
        f"Command: `{command}`\n",
        "| run | Q mean | Q max | Q min | real terminations | head recall / false alarms at " + ", ".join(map(str, THRESHOLDS)) + " |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        head = r.get("termination_head")
        cells = (
            ", ".join(f"{head[str(t)]['recall']:.2f} / {head[str(t)]['false_alarm_rate']:.3f}" for t in THRESHOLDS) if head else "no head"
        )
        lines.append(
            f"| {r['run']} | {r['q_mean']:.2f} | {r['q_max']:.2f} | {r['q_min']:.2f} | {r.get('real_terminations', '–')} | {cells} |"
        )
    outcome_rows = [(r["run"], outcome, v) for r in results for outcome, v in r.get("one_step_by_outcome", {}).items()]
    if outcome_rows:
        lines += [
            "",
            "The learned model's one-step predictions on the same states, by the real step's outcome:",
            "",
            "| run | real outcome | steps | frame exact | whole transition right (frame, reward class, termination) |",
            "|---|---|---|---|---|",
        ]
        lines += [
            f"| {run} | {outcome} | {v['steps']} | {v['frame_exact']:.3f} | {v['transition_right']:.3f} |"
            for run, outcome, v in outcome_rows
        ]
    (RESULTS / f"{args.name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
