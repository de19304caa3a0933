"""
RL Baselines3 Zoo integration: registers ``dyna_dqn`` in rl_zoo3's algorithm table and Optuna sampler
tables, then hands over to rl_zoo3's own ``train`` and ``enjoy``. Every rl_zoo3 flag keeps working. Without
``-conf`` the configs shipped inside the package are used (``sb3_dyna/zoo_configs/dyna_dqn.yml``).

    sb3-dyna train --algo dyna_dqn --env CartPole-v1
    python -m sb3_dyna.zoo train --algo dyna_dqn --env PongNoFrameskip-v4 -conf zoo_configs/dyna_dqn.yml
    sb3-dyna train --algo dyna_dqn --env MinAtar/Breakout-v1 -conf zoo_configs/dyna_dqn.yml -optimize --n-trials 20
    sb3-dyna enjoy --algo dyna_dqn --env PongNoFrameskip-v4 -f logs/
"""

import functools
import inspect
import sys
from itertools import takewhile
from pathlib import Path
from typing import Any

import optuna
import yaml

from sb3_dyna.dyna_dqn import DynaDQN
from sb3_dyna.envs import MINATAR_MAX_EPISODE_STEPS, register_minatar
from sb3_dyna.settings import GROUPS, LEGACY_NAMES, SWITCH_NAMES, layered

ALGO = "dyna_dqn"
CONFIGS = Path(__file__).resolve().parent / "zoo_configs"  # shipped with the package (package data)
DEFAULT_CONFIG = CONFIGS / "dyna_dqn.yml"
# keys rl_zoo3 consumes itself instead of passing them to the algorithm
ZOO_KEYS = {
    "n_timesteps",
    "policy",
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "n_envs",
    "normalize",
    "normalize_kwargs",
    "callback",
    "monitor_kwargs",
    "env_kwargs",
    "eval_env_kwargs",
    "policy_kwargs",
}
# DynaDQN's own settings (sb3_dyna.settings): all literal values, so all checked, strings included
DYNA_KEYS = {*SWITCH_NAMES, *GROUPS, *LEGACY_NAMES}
# K values: the paper's grid 10..200 plus small ones for CPU budgets
PLANNING_HORIZONS = [1, 2, 3, 5, 10, 20, 50, 100, 150, 200]


def sample_dyna_dqn_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna sampler for rl_zoo3's ``-optimize``: the SA-greedy scale factor beta (log scale, around the
    paper's Figure 5a range widened to 0.01..5) and the planning horizon K.

    :return: DynaDQN keyword arguments, merged by rl_zoo3 over the YAML entry
    """
    params = {
        "sa_beta": trial.suggest_float("sa_beta", 0.01, 5.0, log=True),
        "planning_horizon": trial.suggest_categorical("planning_horizon", PLANNING_HORIZONS),
    }
    return convert_dyna_dqn_params(params)


def convert_dyna_dqn_params(params: dict[str, Any]) -> dict[str, Any]:
    """Turn a trial's parameters (as rl_zoo3 stores them) into DynaDQN keyword arguments."""
    unknown = set(params) - allowed_keys()
    if unknown:
        raise ValueError(f"dyna_dqn trial parameters {sorted(unknown)} are not DynaDQN arguments")
    return dict(params)


def allowed_keys() -> set[str]:
    """The keyword arguments DynaDQN takes: its signature and the deprecated flat names."""
    return (set(inspect.signature(DynaDQN.__init__).parameters) | set(LEGACY_NAMES)) - {
        "self",
        "policy",
        "env",
        "_init_setup_model",
        "deprecated_kwargs",
    }


def register() -> None:
    """Make ``dyna_dqn`` known to rl_zoo3 (algorithm, sampler, converter) and MinAtar known to gymnasium."""
    import ale_py
    import gymnasium as gym
    from rl_zoo3 import ALGOS
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

    gym.register_envs(ale_py)
    register_minatar()
    from rl_zoo3.exp_manager import ExperimentManager

    ALGOS[ALGO] = DynaDQN
    HYPERPARAMS_SAMPLER[ALGO] = sample_dyna_dqn_params
    HYPERPARAMS_CONVERTER[ALGO] = convert_dyna_dqn_params  # type: ignore[assignment]  # its argument's name differs
    if not hasattr(ExperimentManager.read_hyperparameters, "merges_groups"):
        ExperimentManager.read_hyperparameters = _merging_groups(ExperimentManager.read_hyperparameters)  # type: ignore[method-assign]


def _merging_groups(read: Any) -> Any:
    """rl_zoo3's ``ExperimentManager.read_hyperparameters``, its ``--hyperparams`` merged into ``dyna_dqn``'s groups
    key by key (rl_zoo3 updates the entry shallowly)."""

    @functools.wraps(read)
    def read_hyperparameters(self: Any) -> Any:
        custom = self.custom_hyperparams
        if self.algo != ALGO or not custom or not str(self.config).endswith((".yml", ".yaml")):
            return read(self)
        name = entry_for(self.config, self.env_name.gym_id)
        if name is None:
            return read(self)
        with open(self.config) as file:
            entry = yaml.safe_load(file)[name]
        # each *_kwargs group given completed with the entry's other keys of it, so that
        # model_training_kwargs:"dict(train_freq=500)" changes one setting instead of dropping the entry's others
        self.custom_hyperparams = {key: value for key, value in layered(entry, custom).items() if key in custom}
        try:
            return read(self)
        finally:
            self.custom_hyperparams = custom

    read_hyperparameters.merges_groups = True  # type: ignore[attr-defined]
    return read_hyperparameters


def check_config(path: str | Path) -> None:
    """
    Validate every entry of a YAML file for ``dyna_dqn`` before training starts: unknown keys and bad
    values raise a ValueError naming the file, the entry and the key.
    """
    with open(path) as file:
        entries = yaml.safe_load(file) or {}
    allowed = allowed_keys()
    for entry, settings in entries.items():
        if not isinstance(settings, dict):
            raise ValueError(f"{path}: entry {entry!r} must be a mapping of hyperparameters")
        for key in settings:
            if key not in allowed and key not in ZOO_KEYS:
                raise ValueError(f"{path}: entry {entry!r}: unknown key {key!r} (not a DynaDQN argument nor an rl_zoo3 key)")
        # rl_zoo3 turns some strings of DQN's settings into objects (schedules, classes): those are left to it
        literal = {
            k: v for k, v in settings.items() if k not in ZOO_KEYS and (not isinstance(v, str) or k in DYNA_KEYS or k == "model_class")
        }
        try:
            DynaDQN.check_settings(literal)
        except (TypeError, ValueError) as error:
            raise ValueError(f"{path}: entry {entry!r}: {error}") from error


def with_minatar_time_limit(argv: list[str]) -> list[str]:
    """
    MinAtar has no time limit: a Seaquest agent resting at the surface never ends an episode, and rl_zoo3's
    evaluation would never return. For a MinAtar ``--env``, add ``make_minatar_env``'s limit to ``--env-kwargs``
    (rl_zoo3 passes it on to the evaluation env too) and to ``--eval-env-kwargs`` where given, unless the user
    set ``max_episode_steps`` there (``max_episode_steps:None`` turns the limit off).

    :param argv: rl_zoo3 ``train`` arguments
    :return: the arguments, with the limit added where needed
    """
    env = next((argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == "--env"), None)
    env = env or next((arg.split("=", 1)[1] for arg in argv if arg.startswith("--env=")), "")
    if not env.startswith("MinAtar/"):
        return argv
    argv, limit = list(argv), f"max_episode_steps:{MINATAR_MAX_EPISODE_STEPS}"
    for flag in ("--env-kwargs", "--eval-env-kwargs"):
        if flag in argv:
            values = takewhile(lambda arg: not arg.startswith("-"), argv[argv.index(flag) + 1 :])
            if not any(value.startswith("max_episode_steps:") for value in values):
                argv.insert(argv.index(flag) + 1, limit)
        elif flag == "--env-kwargs":
            argv += [flag, limit]
    return argv


def flag_value(argv: list[str], *flags: str) -> str | None:
    """The value of the first of ``flags`` in ``argv`` (``--flag value`` or ``--flag=value``), None when absent."""
    for i, arg in enumerate(argv):
        for flag in flags:
            if arg == flag and i + 1 < len(argv):
                return argv[i + 1]
            if arg.startswith(flag + "="):
                return arg.split("=", 1)[1]
    return None


def entry_for(config: str | Path, env_id: str) -> str | None:
    """The entry of a YAML file rl_zoo3 would read for ``env_id``: its own, else the ``atari`` one for an Atari id."""
    with open(config) as file:
        entries = yaml.safe_load(file) or {}
    if env_id in entries:
        return env_id
    return "atari" if "atari" in entries and "NoFrameskip" in env_id else None


def main(argv: list[str] | None = None) -> None:
    """``sb3-dyna train|enjoy [rl_zoo3 flags]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("train", "enjoy"):
        print("usage: sb3-dyna {train,enjoy} [rl_zoo3 arguments, e.g. --algo dyna_dqn --env CartPole-v1]")
        raise SystemExit(2)
    command, rest = argv[0], argv[1:]
    register()
    config = flag_value(rest, "-conf", "--conf-file")
    if command == "train" and config is None and flag_value(rest, "--algo") == ALGO:
        config = str(DEFAULT_CONFIG)  # rl_zoo3 would look for a dyna_dqn.yml of its own, which it does not have
        rest = [*rest, "--conf-file", config]
    if config is not None and config.endswith((".yml", ".yaml")):
        check_config(config)
        env_id = flag_value(rest, "--env")
        if command == "train" and env_id is not None and entry_for(config, env_id) is None:
            with open(config) as file:
                entries = [name for name in (yaml.safe_load(file) or {}) if name not in ("atari", "minatar")]
            raise SystemExit(
                f"sb3-dyna: {config} has no entry for --env {env_id}; its entries: {', '.join(entries)} "
                "(and any *NoFrameskip-v4 Atari id). Add one, or pass -conf with a file that has it."
            )
    if command == "train":
        limited = with_minatar_time_limit(rest)
        if limited != rest:
            print(
                f"sb3-dyna: MinAtar episodes are truncated at {MINATAR_MAX_EPISODE_STEPS} steps (set --env-kwargs max_episode_steps:N or :None)"
            )
        sys.argv = [f"sb3-dyna {command}", *limited]
        from rl_zoo3.train import train

        train()
    else:
        sys.argv = [f"sb3-dyna {command}", *rest]
        from rl_zoo3.enjoy import enjoy

        enjoy()


if __name__ == "__main__":
    main()
