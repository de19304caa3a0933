"""
`make demo`: train Dyna-Validator on MinAtar Breakout, where the validator accepts the learned model's frames
within a few CPU minutes, and on ALE Pong, the paper's domain, where a short CPU budget does not get that far.
For each: the evaluation return, the imagined transitions that reached Q-learning, a saved model, and a PNG and
GIF of imagined vs real frames from the same start state with the validator's score under each imagined frame.

    python examples/demo.py --out demo_output                        # Breakout 30k steps, Pong 10k steps
    python examples/demo.py --minatar-timesteps 50000 --timesteps 0   # Breakout only
"""

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import stable_baselines3
import torch
import yaml
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_dyna import DynaDQN, make_atari_vec_env, make_minatar_env
from sb3_dyna.settings import grouped
from sb3_dyna.visualize import imagine_beside_real, save_gif, save_strip
from sb3_dyna.zoo import CONFIGS, ZOO_KEYS


def breakout(timesteps: int, seed: int, out: Path) -> tuple[DynaDQN, object, object]:
    """The strong protocol's tuned Dyna-Validator (zoo_configs/dyna_dqn_tuned.yml): a calibrated validator, a 1-step model."""
    env_id = "MinAtar/Breakout-v1"
    entry = yaml.safe_load((CONFIGS / "dyna_dqn_tuned.yml").read_text())[env_id]
    settings = grouped({k: v for k, v in entry.items() if k not in ZOO_KEYS})
    model = DynaDQN("MinAtarPolicy", make_minatar_env(env_id, seed=seed), seed=seed, tensorboard_log=str(out / "tb"), **settings)
    model.learn(timesteps, tb_log_name="breakout")
    return model, make_minatar_env(env_id, seed=seed + 100), make_minatar_env(env_id, seed=seed + 200)


def pong(timesteps: int, seed: int, out: Path) -> tuple[DynaDQN, object, object]:
    """The paper's validator (T = 0.8) with data-efficient DQN settings."""
    env_id = "PongNoFrameskip-v4"
    model = DynaDQN(
        "CnnPolicy",
        make_atari_vec_env(env_id, n_envs=1, seed=seed),
        buffer_size=50_000,
        learning_starts=1_000,  # data-efficient settings: learning starts early, frequent target updates
        target_update_interval=1_000,
        gamma=0.95,  # paper
        planning_freq=500,
        model_training_kwargs={"learning_starts": 1_000},
        seed=seed,
        tensorboard_log=str(out / "tb"),
    )
    model.learn(timesteps, tb_log_name="pong")
    evaluation = make_atari_vec_env(env_id, n_envs=1, seed=seed + 100, wrapper_kwargs={"terminal_on_life_loss": False})
    return model, evaluation, make_atari_vec_env(env_id, n_envs=1, seed=seed + 200)


def panel(name: str, build, timesteps: int, seed: int, out: Path) -> dict:
    start = time.time()
    model, eval_env, picture_env = build(timesteps, seed, out)
    minutes = (time.time() - start) / 60
    mean_return, std_return = evaluate_policy(model, eval_env, n_eval_episodes=3, deterministic=True)
    model.save(out / f"dyna_{name}")
    strip = imagine_beside_real(model, picture_env, horizon=10, warmup_steps=3)
    threshold = model.acceptance_threshold
    accepted = strip.scores > threshold
    prefix = int(np.argmin(accepted)) if not accepted.all() else len(accepted)  # what planning would have kept
    picture = save_strip(strip, out / f"imagined_vs_real_{name}.png", threshold, title=f"{name}: after {timesteps} real steps")
    save_gif(strip, out / f"imagined_vs_real_{name}.gif")
    return {
        "timesteps": timesteps,
        "train_minutes": round(minutes, 2),
        "eval_return_mean": mean_return,
        "eval_return_std": std_return,
        "imagined_transitions_accepted": model.n_imagined,  # over training: what reached Q-learning
        "model_updates": model.n_model_updates,
        "acceptance_threshold": round(float(threshold), 4),
        "picture_accepted_prefix": prefix,
        "picture_validator_scores": [round(float(s), 3) for s in strip.scores],
        "picture_frame_mse": [round(float(e), 2) for e in strip.squared_error],
        "model": str(out / f"dyna_{name}.zip"),
        "picture": str(picture),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minatar-timesteps", type=int, default=30_000, help="MinAtar Breakout steps (0: skip)")
    parser.add_argument("--timesteps", type=int, default=10_000, help="ALE Pong steps (0: skip)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="demo_output")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
        },
        "command": " ".join(["python", *sys.argv]),
        "tensorboard": f"tensorboard --logdir {out / 'tb'}",
    }
    for name, build, steps in (("breakout", breakout, args.minatar_timesteps), ("pong", pong, args.timesteps)):
        if steps > 0:
            summary[name] = panel(name, build, steps, args.seed, out)
            print(json.dumps({name: summary[name]}), flush=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
