"""
`make demo`: train Dyna-Validator on ALE Pong for a short CPU budget, print the dyna metrics and the
evaluation return, save the model, and write a PNG of imagined vs real frames from the same start state.

    python examples/demo.py --timesteps 10000 --out demo_output
"""

import argparse
import json
import platform
import sys
import time
from pathlib import Path

from stable_baselines3.common.evaluation import evaluate_policy

from sb3_dyna import DynaDQN, make_atari_vec_env
from sb3_dyna.visualize import imagine_beside_real, save_gif, save_strip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="PongNoFrameskip-v4")
    parser.add_argument("--timesteps", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="demo_output")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    env = make_atari_vec_env(args.env, n_envs=1, seed=args.seed)
    model = DynaDQN(
        "CnnPolicy",
        env,
        buffer_size=50_000,
        learning_starts=1_000,  # data-efficient settings: learning starts early, frequent target updates
        target_update_interval=1_000,
        gamma=0.95,  # paper
        model_learning_starts=1_000,
        planning_freq=500,
        verbose=1,
        seed=args.seed,
        tensorboard_log=str(out / "tb"),
    )
    start = time.time()
    model.learn(args.timesteps, log_interval=1, progress_bar=False)
    model.logger.dump(model.num_timesteps)
    minutes = (time.time() - start) / 60

    eval_env = make_atari_vec_env(args.env, n_envs=1, seed=args.seed + 100, env_kwargs=None, wrapper_kwargs={"terminal_on_life_loss": False})
    mean_return, std_return = evaluate_policy(model, eval_env, n_eval_episodes=1, deterministic=True)
    model.save(out / "dyna_pong")

    strip = imagine_beside_real(model, make_atari_vec_env(args.env, n_envs=1, seed=args.seed + 200), horizon=10)
    picture = save_strip(strip, out / "imagined_vs_real.png", model.validator_threshold,
                         title=f"{args.env}: after {args.timesteps} real steps")  # fmt: skip
    save_gif(strip, out / "imagined_vs_real.gif")
    import stable_baselines3
    import torch

    summary = {
        "machine": {"cpu": platform.processor() or platform.machine(), "torch_threads": torch.get_num_threads(),
                    "torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__},
        "command": " ".join(["python", *sys.argv]),
        "env": args.env,
        "timesteps": args.timesteps,
        "train_minutes": round(minutes, 2),
        "eval_return_mean": mean_return,
        "eval_return_std": std_return,
        "imagined_transitions": model.n_imagined,
        "model_updates": model.n_model_updates,
        "imagined_frame_mse_per_step": [round(float(e), 1) for e in strip.squared_error],
        "validator_scores": [round(float(s), 3) for s in strip.scores],
        "model": str(out / "dyna_pong.zip"),
        "picture": str(picture),
        "gif": str(out / "imagined_vs_real.gif"),
        "tensorboard": f"tensorboard --logdir {out / 'tb'}",
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
