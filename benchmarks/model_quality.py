"""
Model and validator quality against the real emulator (issue: evidence, section 3).

Trains DynaDQN for a budget, then on fresh real data:
  1. k-step prediction error (k = 1, 3, 5, 10, 20) on held-out real windows, beside "copy the last frame";
  2. validator ROC-AUC on real vs predicted next frames (held out);
  3. planning compute: model steps the early-stopping planner runs vs the full m*K, K = 10, 50, 100;
  4. ground truth for imagined rollouts: from real start states, the model is rolled out K steps while the
     real environment is stepped with the same actions (lockstep, no sticky actions, so the emulator is the
     exact ground truth); per-frame true error of frames the validator accepted vs rejected, and the accepted
     prefix length vs the first step whose true error crosses a threshold.

    python benchmarks/model_quality.py --env MinAtar/Breakout-v1 --timesteps 30000 --rollouts 50   # published
    python benchmarks/model_quality.py --env PongNoFrameskip-v4 --timesteps 10000 --rollouts 20   # published
Writes benchmarks/results/model_quality_<env>.json, .md and a rollout picture (_rollout.png, .gif), or into --out.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from machine import commit, describe_machine
from stable_baselines3.common.callbacks import BaseCallback

from sb3_dyna import DynaDQN, make_atari_vec_env, make_minatar_env
from sb3_dyna.simulators import LearnedSimulator, roll_along
from sb3_dyna.visualize import EpisodeContext, imagine_beside_real, rollout_beside_real, save_gif, save_strip

RESULTS = Path(__file__).resolve().parent / "results"


class ProgressPrinter(BaseCallback):
    """Prints the step count and the model's update count every ``every`` real steps."""

    def __init__(self, every: int) -> None:
        super().__init__()
        self.every = every

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            print(
                f"  step {self.num_timesteps}: {self.model.n_model_updates} model updates, {self.model.n_imagined} imagined injected",
                flush=True,
            )
        return True


def make_env(env_id: str, seed: int):
    if env_id.startswith("MinAtar/"):
        return make_minatar_env(env_id, seed=seed), "MinAtarPolicy"
    return make_atari_vec_env(env_id, seed=seed), "CnnPolicy"


def auc(real: np.ndarray, fake: np.ndarray) -> float:
    order = np.argsort(np.concatenate([real, fake]), kind="mergesort")
    ranks = np.empty(len(order))
    ranks[order] = np.arange(1, len(order) + 1)
    return float((ranks[: len(real)].sum() - len(real) * (len(real) + 1) / 2) / (len(real) * len(fake)))


def k_step_errors(model: DynaDQN, windows, horizon: int):
    spec, device = model.frame_spec, model.device
    obs = th.as_tensor(windows.obs, device=device)
    last = spec.newest(obs).float()
    rows = []
    with th.inference_mode():
        start = LearnedSimulator(model.env_model).start(obs, th.as_tensor(windows.reward_history, device=device), None, windows.to(device))
        for k, step in enumerate(roll_along(model.env_model, start, th.as_tensor(windows.actions[:, :horizon], device=device))):
            truth = th.as_tensor(windows.next_frames[:, k], device=device).float()
            rows.append(
                {
                    "k": k + 1,
                    "model_mse": float(((step.frame.float() - truth) ** 2).mean()),
                    "copy_last_mse": float(((last - truth) ** 2).mean()),
                }
            )
    return rows


def lockstep(model: DynaDQN, env_id: str, n_rollouts: int, horizon: int, seed: int, error_threshold: float):
    """Model rollouts beside the real environment, driven by the same (greedy, epsilon 0.1) actions.

    Each rollout starts in a fresh episode, a random 0-4 greedy real steps in (short, so that the real episode
    usually outlasts the rollout: a random MinAtar Breakout episode lasts about 9 steps). A rollout ends at the
    horizon or where the real episode ends, since no ground truth exists beyond it; the mean length is reported."""
    rng = np.random.default_rng(seed)
    env = DynaDQN._wrap_env(make_env(env_id, seed)[0], verbose=0, monitor_wrapper=False)
    accepted_err, rejected_err, prefix_vs_truth = [], [], []
    for _ in range(n_rollouts):
        obs = env.reset()
        context = EpisodeContext(model.frame_spec, getattr(model.env_model, "context_frames", None) or 0)
        context.reset(obs)
        for _ in range(int(rng.integers(0, 5))):
            action = model.predict(obs, deterministic=True)[0]
            obs, _, dones, _ = env.step(action)
            context.step(int(action[0]), obs, bool(dones[0]))
        rollout = rollout_beside_real(model, env, obs, horizon, epsilon=0.1, rng=rng, context=context)
        accepted = rollout.scores > model.validator_threshold
        prefix = int(np.argmin(accepted)) if not accepted.all() else len(accepted)  # the planner's accepted prefix
        for i, err in enumerate(rollout.squared_error):
            (accepted_err if i < prefix else rejected_err).append(float(err))
        crossing = next((i for i, e in enumerate(rollout.squared_error) if e > error_threshold), len(accepted))
        prefix_vs_truth.append((prefix, crossing))
    prefixes = np.array(prefix_vs_truth)
    return {
        "rollouts": n_rollouts,
        "horizon": horizon,
        "error_threshold": error_threshold,
        "start": "fresh episode per rollout",
        "accepted_frames": len(accepted_err),
        "rejected_frames": len(rejected_err),
        "true_mse_accepted": float(np.mean(accepted_err)) if accepted_err else None,
        "true_mse_rejected": float(np.mean(rejected_err)) if rejected_err else None,
        "mean_rollout_length": (len(accepted_err) + len(rejected_err)) / n_rollouts,
        "mean_accepted_prefix": float(prefixes[:, 0].mean()),
        "mean_first_step_over_threshold": float(prefixes[:, 1].mean()),
        "prefix_le_truth_fraction": float((prefixes[:, 0] <= prefixes[:, 1]).mean()),
    }


def planning_compute(model: DynaDQN, horizons=(10, 50, 100), rounds: int = 10, seed: int = 0) -> list[dict]:
    """The validator's compute saving: model steps actually run by the early-stopping planner vs the full m*K,
    from the trained model's own recent real states (nothing is injected)."""
    rng, rows = np.random.default_rng(seed), []
    context_frames = getattr(model.env_model, "context_frames", None)
    full_horizon = model.planner.horizon
    for horizon in horizons:
        model.planner.horizon = horizon
        steps = accepted = 0
        for _ in range(rounds):
            start = model.recent_buffer.sample(model.n_rollouts, 1, rng, context_frames=context_frames)
            imagined = model.planner.rollout(
                start.obs, start.reward_history, start.previous_actions, model.exploration_rate, rng, context=start
            )
            steps, accepted = steps + imagined.model_steps, accepted + len(imagined.actions)
        full = rounds * model.n_rollouts * horizon
        rows.append(
            {
                "K": horizon,
                "m": model.n_rollouts,
                "rounds": rounds,
                "model_steps": steps,
                "full_m_times_K": full,
                "compute_fraction": steps / full,
                "accepted": accepted,
                "mean_accepted_length": accepted / (rounds * model.n_rollouts),
            }
        )
    model.planner.horizon = full_horizon
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="MinAtar/Breakout-v1")
    parser.add_argument("--timesteps", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rollouts", type=int, default=50)
    parser.add_argument("--out", default=str(RESULTS), help="folder for the result files")
    args = parser.parse_args()
    start = time.time()
    env, policy = make_env(args.env, args.seed)
    model = DynaDQN(policy, env, seed=args.seed, buffer_size=50_000, learning_starts=1000, model_learning_starts=1000)
    print(f"training DynaDQN on {args.env} for {args.timesteps} real steps", flush=True)
    model.learn(args.timesteps, callback=ProgressPrinter(every=max(args.timesteps // 10, 1)))
    print("collecting held-out real data (another seed, 5000 steps)", flush=True)
    # fresh held-out real data, from another seed
    held_out = DynaDQN(
        policy,
        make_env(args.env, args.seed + 1)[0],
        seed=args.seed + 1,
        learning_starts=10**9,
        model_learning_starts=10**9,
        buffer_size=10_000,
    )
    held_out.learn(5000)
    rng = np.random.default_rng(args.seed)
    ks = [1, 3, 5, 10, 20]
    context_frames = getattr(model.env_model, "context_frames", None)  # a model with memory reads earlier frames
    windows = held_out.recent_buffer.sample(256, max(ks), rng, context_frames=context_frames)
    errors = [row for row in k_step_errors(model, windows, max(ks)) if row["k"] in ks]
    print("k-step errors:", errors, flush=True)
    one = held_out.recent_buffer.sample(1000, 1, rng, context_frames=context_frames)
    spec = model.frame_spec
    with th.inference_mode():
        obs = th.as_tensor(one.obs, device=model.device)
        actions = th.as_tensor(one.actions[:, 0], device=model.device)
        start = LearnedSimulator(model.env_model).start(
            obs, th.as_tensor(one.reward_history, device=model.device), None, one.to(model.device)
        )
        fake = model.env_model.predict_frames(start, actions)
        real = th.as_tensor(one.next_frames[:, 0], device=model.device)
        real_scores = model.validator.probability(spec.context(obs), real, actions).cpu().numpy()
        fake_scores = model.validator.probability(spec.context(obs), fake, actions).cpu().numpy()
    different = (fake != real).flatten(1).any(1).cpu().numpy()
    threshold = 0.01 if spec.kind == "binary" else 100.0  # a wrong cell in 100 (binary); RMSE 10 grey levels (pixels)
    print("planning compute with early stopping", flush=True)
    compute = planning_compute(model, seed=args.seed + 3)
    print(f"lockstep ground truth: {args.rollouts} rollouts of 20 steps", flush=True)
    ground_truth = lockstep(model, args.env, args.rollouts, 20, args.seed + 2, threshold)
    result = {
        "env": args.env,
        "timesteps": args.timesteps,
        "seed": args.seed,
        "model_updates": model.n_model_updates,
        "imagined_during_training": model.n_imagined,
        "k_step_error": errors,
        "validator": {
            "roc_auc_real_vs_predicted": auc(real_scores, fake_scores[different]) if different.any() else None,
            "identical_predictions": float(1 - different.mean()),
            "real_accepted": float((real_scores > model.validator_threshold).mean()),
            "predicted_accepted": float((fake_scores > model.validator_threshold).mean()),
        },
        "validator_by_threshold": [  # what each T would accept: real frames, exact predictions, wrong predictions
            {
                "T": t,
                "real": float((real_scores > t).mean()),
                "exact_predicted": float((fake_scores[~different] > t).mean()) if (~different).any() else None,
                "wrong_predicted": float((fake_scores[different] > t).mean()) if different.any() else None,
            }
            for t in (0.5, 0.6, 0.7, 0.8, 0.9)
        ],
        "planning_compute": compute,
        "lockstep_ground_truth": ground_truth,
        "machine": describe_machine(),
        "commit": commit(),
        "command": " ".join(["python", *sys.argv]),
        "wall_s": round(time.time() - start, 1),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = args.env.replace("/", "-")
    (out / f"model_quality_{name}.json").write_text(json.dumps(result, indent=2))
    lines = [
        f"# Model quality on {args.env} after {args.timesteps} real steps ({model.n_model_updates} model updates)",
        "",
        f"Command: `{result['command']}`",
        "",
        "| k | model MSE | copy-last MSE |",
        "|---|---|---|",
    ]
    lines += [f"| {r['k']} | {r['model_mse']:.4g} | {r['copy_last_mse']:.4g} |" for r in errors]
    lines += [
        "",
        f"Validator: {result['validator']}",
        "",
        "Share of held-out frames each threshold T accepts (score > T):",
        "",
        "| T | real frames | exact predictions | wrong predictions |",
        "|---|---|---|---|",
    ]
    share = lambda x: "–" if x is None else f"{x:.3f}"  # noqa: E731
    lines += [
        f"| {r['T']} | {share(r['real'])} | {share(r['exact_predicted'])} | {share(r['wrong_predicted'])} |"
        for r in result["validator_by_threshold"]
    ]
    lines += [
        "",
        f"Lockstep ground truth: {result['lockstep_ground_truth']}",
        "",
        "Planning compute with early stopping (model steps run vs the full m*K, from recent real states):",
        "",
        "| K | model steps run | full m*K | fraction | mean accepted length |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['K']} | {r['model_steps']} | {r['full_m_times_K']} | {r['compute_fraction']:.3f} | {r['mean_accepted_length']:.2f} |"
        for r in compute
    ]
    # the picture: one greedy K = 10 rollout beside the real emulator, validator score under each frame
    strip = imagine_beside_real(model, make_env(args.env, args.seed + 4)[0], horizon=10, warmup_steps=3 if spec.kind == "binary" else 60)
    title = f"{args.env}: {model.n_model_updates} model updates"
    save_strip(strip, out / f"model_quality_{name}_rollout.png", model.validator_threshold, title=title)
    save_gif(strip, out / f"model_quality_{name}_rollout.gif", scale=max(3, 200 // spec.frame_shape[-1]))
    lines += [
        "",
        f"![imagined vs real](model_quality_{name}_rollout.png) ([GIF](model_quality_{name}_rollout.gif): real left, imagined right)",
    ]
    (out / f"model_quality_{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
