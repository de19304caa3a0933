"""rl_zoo3 integration, run through the real command line (``python -m sb3_dyna.zoo``)."""

import glob
import subprocess
import sys
from pathlib import Path

import optuna
import pytest

from sb3_dyna import DynaDQN
from sb3_dyna.settings import merged
from sb3_dyna.zoo import check_config, with_minatar_time_limit

ROOT = Path(__file__).resolve().parent.parent
CONF = str(ROOT / "zoo_configs" / "dyna_dqn.yml")
# small budgets: learning and planning start early, few rollouts (a group given here keeps the entry's other keys)
FAST = [
    "learning_starts:100",
    "planning_freq:100",
    "n_rollouts:8",
    "buffer_size:5000",
    "model_training_kwargs:dict(learning_starts=100,train_freq=100,gradient_steps=5)",
    "validator_training_kwargs:dict(gradient_steps=5)",
]


def zoo(*args, cwd):
    result = subprocess.run([sys.executable, "-m", "sb3_dyna.zoo", *args], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


@pytest.mark.slow
@pytest.mark.parametrize("env_id, steps", [("MinAtar/Breakout-v1", 400), ("PongNoFrameskip-v4", 300)])
def test_train_from_yaml(tmp_path, env_id, steps):
    zoo(
        "train",
        "--algo",
        "dyna_dqn",
        "--env",
        env_id,
        "-conf",
        CONF,
        "-n",
        str(steps),
        "-f",
        str(tmp_path),
        "--seed",
        "0",
        "--hyperparams",
        *FAST,
        "sa_beta:0.7",
        cwd=tmp_path,
    )
    (saved,) = glob.glob(str(tmp_path / "dyna_dqn" / "*" / "*.zip"))
    model = DynaDQN.load(saved)
    assert isinstance(model, DynaDQN)
    assert model.sa_beta == 0.7  # from --hyperparams
    assert (model.planning_horizon, model.validator_threshold, model.n_rollouts) == (10, 0.8, 8)  # YAML, then flag
    assert model.gamma == (0.99 if "MinAtar" in env_id else 0.95)
    training = model.settings.model_training  # the flag's keys over the entry's model_training_kwargs, the rest kept
    assert (training.train_freq, training.gradient_steps, training.batch_size) == (100, 5, 32)
    assert list(training.learning_rate) == [1e-4, 1e-5, 1e-5]
    assert model.settings.validator_training.learning_rate == 2e-4
    (args,) = glob.glob(str(tmp_path / "dyna_dqn" / "**" / "args.yml"), recursive=True)
    assert ("max_episode_steps: 10000" in Path(args).read_text()) == ("MinAtar" in env_id)  # rl_zoo3 recorded the limit


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--env", "MinAtar/Seaquest-v1"], ["--env", "MinAtar/Seaquest-v1", "--env-kwargs", "max_episode_steps:10000"]),
        (["--env=MinAtar/Seaquest-v1"], ["--env=MinAtar/Seaquest-v1", "--env-kwargs", "max_episode_steps:10000"]),
        (
            ["--env", "MinAtar/Seaquest-v1", "--env-kwargs", "a:1", "-n", "5"],
            ["--env", "MinAtar/Seaquest-v1", "--env-kwargs", "max_episode_steps:10000", "a:1", "-n", "5"],
        ),
        (
            ["--env", "MinAtar/Seaquest-v1", "--env-kwargs", "max_episode_steps:None"],
            ["--env", "MinAtar/Seaquest-v1", "--env-kwargs", "max_episode_steps:None"],
        ),  # the user's choice stands
        (
            ["--env", "MinAtar/Seaquest-v1", "--eval-env-kwargs", "b:2"],
            [
                "--env",
                "MinAtar/Seaquest-v1",
                "--eval-env-kwargs",
                "max_episode_steps:10000",
                "b:2",
                "--env-kwargs",
                "max_episode_steps:10000",
            ],
        ),
        (["--env", "PongNoFrameskip-v4"], ["--env", "PongNoFrameskip-v4"]),  # ALE has its own limit
    ],
)
def test_minatar_gets_a_time_limit_through_the_zoo(argv, expected):
    assert with_minatar_time_limit(argv) == expected


@pytest.mark.slow
def test_optimize_writes_beta_and_k(tmp_path):
    storage = str(tmp_path / "study.log")
    zoo(
        "train",
        "--algo",
        "dyna_dqn",
        "--env",
        "MinAtar/Breakout-v1",
        "-conf",
        CONF,
        "-n",
        "300",
        "-f",
        str(tmp_path),
        "-optimize",
        "--n-trials",
        "2",
        "--n-jobs",
        "1",
        "--sampler",
        "tpe",
        "--pruner",
        "median",
        "--n-evaluations",
        "1",
        "--eval-episodes",
        "2",
        "--storage",
        storage,
        "--study-name",
        "beta_k",
        "--hyperparams",
        *FAST,
        cwd=tmp_path,
    )
    study = optuna.load_study(
        study_name="beta_k", storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
    )
    assert len(study.trials) == 2
    for trial in study.trials:
        assert {"sa_beta", "planning_horizon"} <= set(trial.params)
    (report,) = glob.glob(str(tmp_path / "dyna_dqn" / "report_*.csv"))  # rl_zoo3's report of the study
    header = Path(report).read_text().splitlines()[0]
    assert "params_sa_beta" in header and "params_planning_horizon" in header


@pytest.mark.slow
def test_two_workers_share_one_study(tmp_path):
    storage = str(tmp_path / "shared.log")
    args = [
        sys.executable,
        "-m",
        "sb3_dyna.zoo",
        "train",
        "--algo",
        "dyna_dqn",
        "--env",
        "MinAtar/Breakout-v1",
        "-conf",
        CONF,
        "-n",
        "200",
        "-optimize",
        "--n-trials",
        "1",
        "--n-evaluations",
        "1",
        "--eval-episodes",
        "1",
        "--storage",
        storage,
        "--study-name",
        "shared",
        "--hyperparams",
        *FAST,
    ]
    workers = [
        subprocess.Popen([*args, "-f", str(tmp_path / f"w{i}")], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        for i in range(2)
    ]
    for worker in workers:
        output = worker.communicate(timeout=600)[0]
        assert worker.returncode == 0, output[-3000:]
    study = optuna.load_study(
        study_name="shared", storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
    )
    assert len(study.trials) == 2


@pytest.mark.parametrize(
    "line, match",
    [
        ("planning_horizon: -1", "planning_horizon"),
        ("validator_threshold: 1.5", "validator_threshold"),
        ("plannnig_horizon: 5", "unknown key 'plannnig_horizon'"),
    ],
)
def test_bad_yaml_names_the_key(tmp_path, line, match):
    config = tmp_path / "bad.yml"
    config.write_text(f"MinAtar/Breakout-v1:\n  policy: MinAtarPolicy\n  n_timesteps: 100\n  {line}\n")
    with pytest.raises(ValueError, match=match) as error:
        check_config(config)
    assert "MinAtar/Breakout-v1" in str(error.value)
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "sb3_dyna.zoo",
            "train",
            "--algo",
            "dyna_dqn",
            "--env",
            "MinAtar/Breakout-v1",
            "-conf",
            str(config),
            "-f",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode != 0 and match.split("'")[0] in result.stderr


def test_shipped_configs_are_valid_and_use_no_deprecated_name():
    """What a user copies from a shipped config is the current API: no flat name of 0.1, and a model built from an
    entry as rl_zoo3 builds it does not warn."""
    import warnings

    import yaml

    from sb3_dyna import make_minatar_env
    from sb3_dyna.settings import LEGACY_NAMES
    from sb3_dyna.zoo import ZOO_KEYS

    names = ("dyna_dqn", "dqn", "rollout_dyna_dqn", "dyna_dqn_strong", "dqn_strong", "dyna_dqn_tuned", "dyna_dqn_sampled")
    assert sorted(path.stem for path in (ROOT / "zoo_configs").glob("*.yml")) == sorted(names)
    for name in names:
        path = ROOT / "zoo_configs" / f"{name}.yml"
        check_config(path)
        for entry, settings in yaml.safe_load(path.read_text()).items():
            assert not set(settings) & set(LEGACY_NAMES), (name, entry, sorted(set(settings) & set(LEGACY_NAMES)))
    entry = yaml.safe_load((ROOT / "zoo_configs" / "dyna_dqn_sampled.yml").read_text())["MinAtar/Breakout-v1"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), **{k: v for k, v in entry.items() if k not in ZOO_KEYS})
    with pytest.warns(DeprecationWarning, match="model_train_freq= is deprecated"):  # as a flat name there would
        DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), model_train_freq=250)


def test_derived_configs_are_what_their_sources_give():
    """Each derived YAML is what ``python -m sb3_dyna.zoo_variants`` makes from its committed source (an edit of one
    without the other fails), the command's --check says so, and the tuned one covers the five MinAtar games."""
    import yaml

    from sb3_dyna import zoo_variants

    for name in zoo_variants.VARIANTS:
        assert (ROOT / "zoo_configs" / name).read_text() == zoo_variants.variant_text(name), f"{name} is stale"
    zoo_variants.main(["--check"])  # exits when stale
    tuned = yaml.safe_load((ROOT / "zoo_configs" / "dyna_dqn_tuned.yml").read_text())
    assert sorted(tuned) == [f"MinAtar/{g}-v1" for g in ("Asterix", "Breakout", "Freeway", "Seaquest", "SpaceInvaders")]
    strong = yaml.safe_load((ROOT / "zoo_configs" / "dyna_dqn_strong.yml").read_text())["MinAtar/Breakout-v1"]
    assert tuned["MinAtar/Breakout-v1"] == merged(strong, zoo_variants.TUNED)


@pytest.mark.slow
def test_diverged_trials_do_not_kill_the_study(tmp_path):
    """Trials whose Q-network and model losses blow up to NaN (learning rate 1e30) still end as trials of the study."""
    storage = str(tmp_path / "diverged.log")
    zoo(
        "train",
        "--algo",
        "dyna_dqn",
        "--env",
        "MinAtar/Breakout-v1",
        "-conf",
        CONF,
        "-n",
        "300",
        "-f",
        str(tmp_path),
        "-optimize",
        "--n-trials",
        "2",
        "--n-evaluations",
        "1",
        "--eval-episodes",
        "1",
        "--storage",
        storage,
        "--study-name",
        "diverged",
        "--hyperparams",
        *FAST,
        "learning_rate:1e30",
        "model_learning_rate:1e30",
        cwd=tmp_path,
    )
    study = optuna.load_study(
        study_name="diverged", storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
    )
    assert len(study.trials) == 2
    assert all(t.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED) for t in study.trials)
