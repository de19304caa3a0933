import csv
import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.envs import FakeImageEnv, IdentityEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

from sb3_dyna import DynaDQN, make_atari_vec_env, make_minatar_env
from tests.conftest import ACCEPT_EVERY_FRAME, FAST_DYNA

DYNA_METRICS = [
    "dyna/model_loss",
    "dyna/reward_loss",
    "dyna/validator_loss",
    "dyna/validator_real_acc",
    "dyna/validator_fake_acc",
    "dyna/accept_rate",
    "dyna/mean_rollout_length",
    "dyna/imagined_transitions",
    "dyna/imagined_fraction_sampled",
    "dyna/curriculum_k",
    "rollout/exploration_rate",
]


def logged_columns(logger):
    with open(f"{logger.get_dir()}/progress.csv") as file:
        rows = list(csv.DictReader(file))
    return {key for row in rows for key, value in row.items() if value != ""}, rows


def test_cartpole_plans_and_logs(memory_logger):
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **FAST_DYNA)
    model.set_logger(memory_logger)
    model.learn(600, log_interval=1)
    columns, rows = logged_columns(memory_logger)
    assert set(DYNA_METRICS) <= columns
    assert model._n_imagined > 0
    assert len(model.replay_buffer.stored_imagined().rewards) > 0
    fractions = [float(r["dyna/imagined_fraction_sampled"]) for r in rows if r.get("dyna/imagined_fraction_sampled")]
    assert max(fractions) > 0
    assert max(int(float(r["dyna/curriculum_k"])) for r in rows if r.get("dyna/curriculum_k")) == 5


def test_each_curriculum_stage_trains_at_its_own_batch_size():
    """The paper's curriculum: 1- and 3-step predictions at batch 32, 5-step ones at batch 8 (the class default)."""
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **FAST_DYNA)
    calls = []
    train_model = model.trainer.train_model

    def recorded(gradient_steps, batch_size, horizon, *args, **kwargs):
        windows = []
        sample = model.recent_buffer.sample
        model.recent_buffer.sample = lambda *a, **k: windows.append(sample(*a, **k)) or windows[-1]
        try:
            return train_model(gradient_steps, batch_size, horizon, *args, **kwargs)
        finally:
            model.recent_buffer.sample = sample
            calls.append({(w.actions.shape[0], w.actions.shape[1]) for w in windows})

    model.trainer.train_model = recorded
    model.learn(600)
    assert calls[0] == {(32, 1)} and {(32, 3)} in calls and calls[-1] == {(8, 5)}  # (windows, steps per window)
    assert model._n_imagined > 0  # the validator still trained and planning ran with the small 5-step batches


@pytest.mark.parametrize("env_factory", [lambda: IdentityEnv(10), lambda: FakeImageEnv(screen_height=40, screen_width=40, n_channels=2)])
def test_runs_where_sb3_dqn_runs(env_factory):
    model = DynaDQN("MlpPolicy" if isinstance(env_factory(), IdentityEnv) else "CnnPolicy", env_factory(), seed=1, **FAST_DYNA)
    model.learn(300)
    assert model._n_model_updates > 0 and model._n_imagined > 0


def test_n_envs_and_frame_stack():
    env = VecFrameStack(DummyVecEnv([lambda: FakeImageEnv(screen_height=40, screen_width=40, n_channels=1)] * 3), 2)
    model = DynaDQN("CnnPolicy", env, seed=0, **FAST_DYNA)
    assert model.frame_stack == 2 and model.frame_spec.frame_size == 1
    model.learn(600)
    buffer, spec = model.replay_buffer, model.frame_spec
    stored = buffer.stored_imagined()
    assert model._n_imagined > 0 and len(stored.obs) > 0
    # every imagined transition is whole: its next stack is its stack shifted by one predicted frame
    obs, next_obs = th.as_tensor(stored.obs), th.as_tensor(stored.next_obs)
    th.testing.assert_close(spec.shift(obs, spec.newest(next_obs)), next_obs)
    assert not th.equal(obs, next_obs)


def test_plain_dqn_switch_is_sb3_dqn():
    """planning_horizon=0 with the linear schedule trains exactly like SB3's DQN."""
    common = dict(learning_starts=50, buffer_size=1000, target_update_interval=100, exploration_final_eps=0.05, seed=3)
    dyna = DynaDQN("MlpPolicy", "CartPole-v1", planning_horizon=0, exploration_strategy="linear", **common).learn(400)
    dqn = DQN("MlpPolicy", "CartPole-v1", **common).learn(400)
    for a, b in zip(dyna.policy.state_dict().values(), dqn.policy.state_dict().values(), strict=True):
        th.testing.assert_close(a, b)
    assert not hasattr(dyna, "env_model")


def test_rollout_dyna_switch_injects_all():
    model = DynaDQN("MlpPolicy", "CartPole-v1", use_validator=False, seed=0, **{**FAST_DYNA, "validator_threshold": 0.8})
    model.learn(300)
    imagined = model.plan()
    assert len(imagined.actions) == model.n_rollouts * model.planning_horizon
    assert model.validator is None


def test_sa_greedy_drives_exploration():
    model = DynaDQN("MlpPolicy", "CartPole-v1", planning_horizon=0, sa_total_episodes=50, seed=0, learning_starts=10**6)
    model.learn(1500)
    n = model._episode_num
    assert model.exploration_rate == pytest.approx(model.sa_schedule(n, 50))
    assert n > 20 and model.exploration_rate < 0.02  # past N/5 = 10 episodes it has cooled


def test_callbacks_progress_bar_and_early_stop():
    class StopAt(BaseCallback):
        def _on_step(self):
            return self.num_timesteps < 150

    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **FAST_DYNA)
    model.learn(1000, callback=[StopAt()], progress_bar=True)
    assert model.num_timesteps == 150


def test_minatar_end_to_end(memory_logger):
    env = make_minatar_env("MinAtar/Breakout-v1", n_envs=1, seed=0)
    model = DynaDQN("MinAtarPolicy", env, seed=0, **ACCEPT_EVERY_FRAME)
    model.set_logger(memory_logger)
    model.learn(400, log_interval=1)
    assert model.frame_spec.kind == "binary" and model.env_model.arch_name == "small"
    assert set(DYNA_METRICS) <= logged_columns(memory_logger)[0]
    stored = model.replay_buffer.stored_imagined().obs
    assert stored.size and set(np.unique(stored)) <= {0, 1}


@pytest.mark.slow
def test_pong_end_to_end(memory_logger):
    env = make_atari_vec_env("PongNoFrameskip-v4", n_envs=1, seed=0)
    model = DynaDQN("CnnPolicy", env, seed=0, **ACCEPT_EVERY_FRAME)
    model.set_logger(memory_logger)
    model.learn(400, log_interval=1)
    model.logger.dump(model.num_timesteps)  # no Pong episode ends in 400 steps, so SB3 has not dumped yet
    assert model.frame_stack == 4 and model.env_model.arch_name == "nature"
    assert set(DYNA_METRICS) <= logged_columns(memory_logger)[0]
    obs, next_obs = model.replay_buffer.stored_imagined()[:2]
    assert len(obs) and obs.shape[1:] == (4, 84, 84) and obs.dtype == np.uint8
    np.testing.assert_array_equal(next_obs[:, :3], obs[:, 1:])  # next stack = stack shifted + prediction


class UpdatesPerStep(BaseCallback):
    """Q-updates made between consecutive real steps."""

    def __init__(self):
        super().__init__()
        self.counts, self.last, self.imagined_before_learning = [], 0, None

    def _on_step(self) -> bool:
        self.counts.append(self.model._n_updates - self.last)
        self.last = self.model._n_updates
        if self.num_timesteps == self.model.learning_starts + 1:
            self.imagined_before_learning = self.model._n_imagined  # planned before Q-learning: owes no updates
        return True


@pytest.mark.parametrize("schedule", ["spread", "burst"])
def test_extra_updates_follow_the_schedule(schedule, memory_logger):
    """
    One extra Q-update per imagined transition (imagined_train_freq=1), about 50 transitions per round of 100 real
    steps: spread, no real step gets more than 1 + 2 extra updates; burst, one step takes the whole round's.
    Either way the extra updates made plus those still owed are the transitions injected once Q-learning ran.
    """
    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env("MinAtar/Breakout-v1", seed=0),
        planning_model="emulator",
        learning_starts=100,
        model_learning_starts=100,
        planning_freq=100,
        n_rollouts=8,
        train_freq=1,
        imagined_train_freq=1,
        imagined_update_schedule=schedule,
        buffer_size=3000,
        seed=0,
    )
    model.set_logger(memory_logger)
    counter = UpdatesPerStep()
    model.learn(1000, callback=counter)
    per_step = np.array(counter.counts[150:])  # after Q-learning and planning have started
    if schedule == "spread":
        assert per_step.max() <= 3 and (per_step >= 2).mean() > 0.3
    else:
        assert per_step.max() >= 40
    extra_made = model._n_updates - (1000 - 100)  # one real update per step after learning_starts
    assert extra_made > 200
    assert extra_made + model.imagined_updates.pending == model._n_imagined - counter.imagined_before_learning


def test_strong_protocol_dqn_is_sb3_dqn():
    """The strong protocol's DQN (zoo_configs/dqn_strong.yml, MinAtar) trains bit-identically to SB3's DQN with its DQN settings."""
    import inspect
    from pathlib import Path

    import yaml

    from sb3_dyna.policies import MinAtarPolicy
    from sb3_dyna.zoo import ZOO_KEYS

    entry = yaml.safe_load((Path(__file__).resolve().parent.parent / "zoo_configs" / "dqn_strong.yml").read_text())["MinAtar/Breakout-v1"]
    settings = {k: v for k, v in entry.items() if k not in ZOO_KEYS} | {"learning_starts": 200, "seed": 5}
    dqn_keys = set(inspect.signature(DQN.__init__).parameters)
    assert settings["planning_horizon"] == 0 and settings["train_freq"] == 1 and settings["exploration_strategy"] == "linear"
    dyna = DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1", seed=5), **settings).learn(600)
    dqn = DQN(MinAtarPolicy, make_minatar_env("MinAtar/Breakout-v1", seed=5), **{k: v for k, v in settings.items() if k in dqn_keys}).learn(
        600
    )
    assert dyna._n_updates == dqn._n_updates == 400
    for a, b in zip(dyna.policy.state_dict().values(), dqn.policy.state_dict().values(), strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0)


class EpisodeEnds(BaseCallback):
    """Counts the real episode ends by kind, as the VecEnv reports them."""

    def __init__(self):
        super().__init__()
        self.terminated = self.truncated = 0

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                truncated = info.get("TimeLimit.truncated", False)
                self.truncated += truncated
                self.terminated += not truncated
        return True


def test_termination_head_learns_terminations_not_truncations(tmp_path, memory_logger):
    # a 15-step time limit on MinAtar Breakout: both kinds of episode end occur (62 terminations and 15 truncations
    # in these 600 steps; most episodes of a young agent end within 20 steps, so a longer limit may truncate none)
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0, max_episode_steps=15)
    settings = {**ACCEPT_EVERY_FRAME, "recent_buffer_size": 2000, "model_predict_termination": True, "model_round_reward": True}
    model = DynaDQN("MinAtarPolicy", env, seed=0, **settings)
    model.set_logger(memory_logger)
    ends = EpisodeEnds()
    model.learn(600, callback=ends, log_interval=1)
    assert ends.terminated > 0 and ends.truncated > 0
    assert model.recent_buffer.terminations.sum() == ends.terminated  # what the head is trained on
    assert "dyna/termination_loss" in logged_columns(memory_logger)[0]
    imagined = model.replay_buffer.stored_imagined()
    assert len(imagined.rewards) and set(np.unique(imagined.rewards)) <= {-1.0, 0.0, 1.0}
    model.save(tmp_path / "model")
    loaded = DynaDQN.load(tmp_path / "model", env=env)
    head, loaded_head = model.env_model.termination_head, loaded.env_model.termination_head
    assert loaded.model_predict_termination and th.equal(head.weight, loaded_head.weight)


def test_unclipped_rewards_warn_once_naming_the_fix():
    import gymnasium as gym
    from gymnasium.wrappers import TransformReward

    env = TransformReward(gym.make("CartPole-v1"), lambda reward: 5.0 * reward)
    model = DynaDQN("MlpPolicy", env, seed=0, **FAST_DYNA)
    with pytest.warns(UserWarning, match="ClipReward") as caught:
        model.learn(120)
    assert sum("ClipReward" in str(w.message) for w in caught) == 1
    clipped = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **FAST_DYNA)  # rewards of 1: nothing to warn about
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        clipped.learn(120)


def test_a_separate_imagined_buffer_keeps_the_real_history_even_in_sb3s_memory_layout(memory_logger):
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    model = DynaDQN(
        "MinAtarPolicy",
        env,
        seed=0,
        imagined_buffer_size=500,
        imagined_batch_fraction=0.5,
        optimize_memory_usage=True,
        replay_buffer_kwargs={"handle_timeout_termination": False},
        **ACCEPT_EVERY_FRAME,
    )
    model.set_logger(memory_logger)
    model.learn(600, log_interval=1)
    buffer = model.replay_buffer
    assert model._n_imagined > 0 and len(buffer.imagined_store) == min(model._n_imagined, 500)
    assert not buffer.imagined.any()  # every row of the replay buffer is real
    _, rows = logged_columns(memory_logger)
    fractions = [float(row["dyna/imagined_fraction_sampled"]) for row in rows if row.get("dyna/imagined_fraction_sampled")]
    assert fractions and fractions[-1] == pytest.approx(0.5)
    # the recent buffer read each next observation from the following row of SB3's memory-efficient layout
    recent = model.recent_buffer
    starts, envs = recent.valid_starts(2)
    np.testing.assert_array_equal(recent.next_frames[starts, envs], recent.obs[(starts + 1) % recent.capacity, envs])


def test_at_realistic_settings_the_validator_decides_what_reaches_the_buffer():
    """
    MinAtar Breakout at the paper's T = 0.8, the learned model's frames judged against the emulator: the validator
    accepts some frames and rejects others, what it accepts is right more often than the model's frames are on
    average, and exactly the accepted frames reached the replay buffer, as imagined rows.
    """
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    settings = {
        **FAST_DYNA,
        "validator_acceptance": "threshold",
        "validator_threshold": 0.8,
        "buffer_size": 10_000,
        "recent_buffer_size": 3000,
        "model_train_freq": 25,
        "model_gradient_steps": 25,
        "validator_gradient_steps": 25,
        "model_curriculum_switch": (3000, 6000),
        "planning_freq": 100,
    }
    model = DynaDQN("MinAtarPolicy", env, seed=0, ground_truth_metrics=True, **settings)
    model.learn(2000)  # about 1,900 model updates: a third of the frames are exact (seed 0: 71 of 209)
    totals = model.diagnostics.validator_truth_totals
    assert 0 < totals["accepted"] < totals["judged"]
    assert totals["precision"] > totals["correct"] / totals["judged"] + 0.1
    wrong, wrong_accepted = totals["judged"] - totals["correct"], totals["accepted"] - totals["accepted_correct"]
    assert (
        totals["wrong_accepted_fraction"] == pytest.approx(wrong_accepted / wrong) and totals["wrong_accepted_fraction"] < totals["recall"]
    )
    assert len(model.replay_buffer.stored_imagined().rewards) == model._n_imagined == totals["accepted"] == totals["injected"]
    assert totals["injected_exact_fraction"] == pytest.approx(totals["precision"])  # the injected rows are the accepted ones
