"""Tune SA-greedy's beta and the planning horizon K with Optuna directly, without rl_zoo3 (MinAtar Breakout)."""

import optuna
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_dyna import DynaDQN, make_minatar_env

BUDGET = 20_000  # real steps per trial


def objective(trial: optuna.Trial) -> float:
    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env("MinAtar/Breakout-v1", seed=trial.number),
        sa_beta=trial.suggest_float("sa_beta", 0.01, 5.0, log=True),
        planning_horizon=trial.suggest_categorical("planning_horizon", [1, 2, 5, 10, 20, 50]),
        learning_starts=1000,
        seed=trial.number,
    )
    model.learn(BUDGET)
    mean_return, _ = evaluate_policy(model, make_minatar_env("MinAtar/Breakout-v1", seed=10_000 + trial.number), n_eval_episodes=10)
    return mean_return


if __name__ == "__main__":
    # a shared storage lets several processes or machines work on one study (see README)
    study = optuna.create_study(direction="maximize", study_name="beta_k", storage="sqlite:///beta_k.db", load_if_exists=True)
    study.optimize(objective, n_trials=10)
    print("best:", study.best_params, study.best_value)
