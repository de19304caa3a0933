"""FrameStackReplayBuffer: each frame stored once, and exactly what SB3's ReplayBuffer returns for the same rows."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecTransposeImage

from sb3_dyna import make_atari_vec_env
from sb3_dyna.frame_buffer import FrameStackReplayBuffer


def atari_stream(buffers, steps, seed=0):
    """Random play of Breakout in 2 envs (life losses end episodes, a 400-frame time limit truncates them), fed
    to every buffer as SB3's off-policy loop feeds its own (terminal observations at episode ends)."""
    env = VecTransposeImage(make_atari_vec_env("BreakoutNoFrameskip-v4", n_envs=2, seed=seed, env_kwargs={"max_episode_steps": 400}))
    rng = np.random.default_rng(seed)
    obs = env.reset()
    for _ in range(steps):
        actions = rng.integers(env.action_space.n, size=2)
        new_obs, rewards, dones, infos = env.step(actions)
        next_obs = new_obs.copy()
        for i in np.flatnonzero(dones):
            next_obs[i] = infos[i]["terminal_observation"]
        for buffer in buffers:
            buffer.add(obs, next_obs, actions.reshape(-1, 1), rewards, dones, infos)
        obs = new_obs
    return env


def test_batches_equal_sb3_replay_buffer_on_a_real_atari_stream():
    space = spaces.Box(0, 255, (4, 84, 84), np.uint8)
    sb3 = ReplayBuffer(300, space, spaces.Discrete(4), device="cpu", n_envs=2)  # 150 rows: the stream wraps around
    ours = FrameStackReplayBuffer(300, space, spaces.Discrete(4), device="cpu", n_envs=2, n_stack=4)
    atari_stream([sb3, ours], 520)
    assert ours.full and ours.pos == 520 % 150
    assert sb3.dones.sum() >= 4 and sb3.timeouts.sum() >= 1  # episode ends of both kinds are in the buffer
    rows = np.arange(150)
    for seed in range(3):  # every row, each time with other envs drawn, and SB3's own random batches
        for sample in (lambda b: b._get_samples(rows), lambda b: b.sample(64)):
            np.random.seed(seed)
            expected = sample(sb3)
            np.random.seed(seed)
            got = sample(ours)
            for name in ("observations", "actions", "next_observations", "dones", "rewards"):
                assert th.equal(getattr(got, name), getattr(expected, name)), name
    # one frame per transition, plus n_stack - 1 and the terminal frames, against two full stacks
    assert ours.nbytes < (sb3.observations.nbytes + sb3.next_observations.nbytes) / 7


def test_dqn_trains_with_it_exactly_as_with_sb3s_buffer(tmp_path):
    """Two learn() calls (the second resets the env in mid-episode), then save/load of the buffer."""

    def train(**kwargs):
        env = make_atari_vec_env("BreakoutNoFrameskip-v4", n_envs=1, seed=0, env_kwargs={"max_episode_steps": 400})
        model = DQN("CnnPolicy", env, buffer_size=500, learning_starts=100, train_freq=4, seed=0, device="cpu", **kwargs)
        model.learn(300)
        # a second learn() resets the env in mid-episode: an episode end without done
        return model.learn(150)

    ours = train(replay_buffer_class=FrameStackReplayBuffer, replay_buffer_kwargs={"n_stack": 4})
    sb3 = train()
    for a, b in zip(ours.policy.state_dict().values(), sb3.policy.state_dict().values(), strict=True):
        assert th.equal(a, b)
    # save_replay_buffer / load_replay_buffer keep every frame
    ours.save_replay_buffer(tmp_path / "replay.pkl")
    loaded = DQN(
        "CnnPolicy",
        ours.get_env(),
        buffer_size=500,
        seed=0,
        device="cpu",
        replay_buffer_class=FrameStackReplayBuffer,
        replay_buffer_kwargs={"n_stack": 4},
    )
    loaded.load_replay_buffer(tmp_path / "replay.pkl")
    np.random.seed(1)
    a = ours.replay_buffer.sample(32)
    np.random.seed(1)
    b = loaded.replay_buffer.sample(32)
    assert all(th.equal(x, y) for x, y in zip(a[:5], b[:5], strict=True))


def test_a_500k_row_fill_stays_within_one_frame_per_transition():
    space = spaces.Box(0, 255, (4, 6, 6), np.uint8)  # small frames: the bound, not Atari's size, is under test
    buffer = FrameStackReplayBuffer(500_000, space, spaces.Discrete(3), device="cpu", n_stack=4)
    frame = np.zeros((1, 1, 6, 6), np.uint8)
    stack = np.zeros((1, 4, 6, 6), np.uint8)
    for step in range(500_000):
        frame[:] = step % 251
        obs, stack = stack, np.concatenate([stack[:, 1:], frame], axis=1)
        buffer.add(obs, stack, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])
    assert buffer.full
    per_transition = buffer.nbytes / 500_000
    # a 36-byte frame, 8 + 1 + 1 bytes of step, history and episode-end flag, 8 of action, 12 of reward, done, timeout
    assert per_transition <= 36 + 8 + 1 + 1 + 8 + 12 + 1, per_transition
    np.random.seed(0)
    batch = buffer.sample(256)
    # each stack holds four consecutive frames of the stream (frame value = step % 251), the next stack the following four
    newest = batch.observations[:, -1, 0, 0].long()
    for back in range(4):
        assert th.equal(batch.observations[:, 3 - back, 0, 0].long(), (newest - back) % 251)
    assert th.equal(batch.next_observations[:, -1, 0, 0].long(), (newest + 1) % 251)


def test_observations_that_are_not_frame_stacks_are_refused():
    space = spaces.Box(0, 255, (2, 3, 3), np.uint8)
    buffer = FrameStackReplayBuffer(10, space, spaces.Discrete(2), device="cpu", n_stack=2)
    first = np.zeros((1, 2, 3, 3), np.uint8)
    first[:, 1] = 5
    second = np.full((1, 2, 3, 3), 7, np.uint8)  # its older frame (7) is not the newest of the last one (5)
    buffer.add(first, second, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])
    with pytest.raises(ValueError, match="VecFrameStack"):
        buffer.add(second, second, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])
    with pytest.raises(ValueError, match="n_stack=3"):
        FrameStackReplayBuffer(10, space, spaces.Discrete(2), n_stack=3)


def test_dyna_dqn_stores_atari_frames_once_and_plans_exactly_as_with_full_stacks():
    """
    The default buffer for VecFrameStack images is the frame-once one, with planning too (imagined transitions are
    kept apart by default); the model, validator and Q-network then train bit for bit as with full-stack storage.
    """
    from sb3_dyna import DynaDQN
    from sb3_dyna.buffers import DynaReplayBuffer
    from sb3_dyna.frame_buffer import FrameStackDynaReplayBuffer
    from tests.conftest import ACCEPT_EVERY_FRAME

    def train(**kwargs):
        env = make_atari_vec_env("PongNoFrameskip-v4", n_envs=2, seed=0)
        settings = {**ACCEPT_EVERY_FRAME, "buffer_size": 600, "n_rollouts": 4, "model_gradient_steps": 2, "validator_gradient_steps": 2}
        return DynaDQN("CnnPolicy", env, seed=0, device="cpu", **settings, **kwargs).learn(260)

    assert (
        DynaDQN("CnnPolicy", make_atari_vec_env("PongNoFrameskip-v4", seed=0), planning_horizon=0).replay_buffer_class
        is FrameStackReplayBuffer
    )
    shared = DynaDQN("CnnPolicy", make_atari_vec_env("PongNoFrameskip-v4", seed=0), imagined_buffer_size=None)
    assert shared.replay_buffer_class is DynaReplayBuffer  # the paper's shared buffer needs full stacks
    frame_once = train()
    full = train(replay_buffer_class=DynaReplayBuffer)
    assert isinstance(frame_once.replay_buffer, FrameStackDynaReplayBuffer) and frame_once._n_imagined > 0
    assert frame_once._n_imagined == full._n_imagined
    for network in ("policy", "env_model", "validator"):
        for a, b in zip(getattr(frame_once, network).state_dict().values(), getattr(full, network).state_dict().values(), strict=True):
            assert th.equal(a, b), network
    np.testing.assert_array_equal(frame_once.recent_buffer.next_frames, full.recent_buffer.next_frames)
    assert frame_once.replay_buffer.nbytes < (full.replay_buffer.observations.nbytes + full.replay_buffer.next_observations.nbytes) / 6


def test_an_env_reset_without_done_is_an_episode_end():
    """A second learn() or set_env resets the env in mid-episode: the next row starts an episode, nothing breaks."""
    space = spaces.Box(0, 255, (2, 3, 3), np.uint8)
    sb3 = ReplayBuffer(20, space, spaces.Discrete(2), device="cpu")
    ours = FrameStackReplayBuffer(20, space, spaces.Discrete(2), device="cpu", n_stack=2)
    frame = lambda value: np.full((1, 1, 3, 3), value, np.uint8)  # noqa: E731
    stack = np.concatenate([frame(0), frame(1)], axis=1)  # an episode start: zeros, then the first frame
    for value in [*range(2, 7), "reset", *range(20, 24)]:
        if value == "reset":  # the agent's last next observation is dropped; the env starts over, no done
            stack = np.concatenate([frame(0), frame(10)], axis=1)
            continue
        next_stack = np.concatenate([stack[:, 1:], frame(value)], axis=1)
        for buffer in (sb3, ours):
            buffer.add(stack, next_stack, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])
        stack = next_stack
    assert ours.ended.sum() == 1 and ours.dones.sum() == 0
    rows = np.arange(sb3.size())
    np.random.seed(0)
    expected = sb3._get_samples(rows)
    np.random.seed(0)
    got = ours._get_samples(rows)
    assert th.equal(got.observations, expected.observations) and th.equal(got.next_observations, expected.next_observations)


def test_imagined_transitions_never_change_a_real_row_and_survive_a_save_load_round_trip(tmp_path):
    """
    The planning variant on a real Atari stream with 2 envs: imagined transitions (more than the store keeps, so it
    wraps) leave every real batch equal to SB3's ReplayBuffer's for the same rows; mixed batches carry them whole;
    SB3's save_replay_buffer format (a pickle of the buffer) brings back real and imagined rows alike.
    """
    from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl

    from sb3_dyna.frame_buffer import FrameStackDynaReplayBuffer

    space = spaces.Box(0, 255, (4, 84, 84), np.uint8)
    sb3 = ReplayBuffer(300, space, spaces.Discrete(4), device="cpu", n_envs=2)
    ours = FrameStackDynaReplayBuffer(
        300, space, spaces.Discrete(4), device="cpu", n_envs=2, n_stack=4, imagined_buffer_size=50, imagined_batch_fraction=0.25
    )
    atari_stream([sb3, ours], 330)
    real_arrays = ("frames", "steps", "history", "ended", "actions", "rewards", "dones", "timeouts")
    before = {name: getattr(ours, name).copy() for name in real_arrays}
    n = 70  # transitions 20..69 stay; each one's pixels name it, its next stack is id + 100
    ids = np.arange(n)
    obs = np.broadcast_to((ids % 251).astype(np.uint8)[:, None, None, None], (n, 4, 84, 84)).copy()
    assert ours.add_imagined(obs, obs + 100, ids % 4, np.ones(n, np.float32), ids % 7 == 0) == 50
    for name in real_arrays:  # no real row touched
        np.testing.assert_array_equal(getattr(ours, name), before[name], err_msg=name)
    rows = np.arange(150)
    np.random.seed(0)
    expected = sb3._get_samples(rows)
    np.random.seed(0)
    got = ours._get_samples(rows)
    for name in ("observations", "actions", "next_observations", "dones", "rewards"):
        assert th.equal(getattr(got, name), getattr(expected, name)), name

    def imagined_part(buffer, seed):
        np.random.seed(seed)
        batch = buffer.sample(64)
        assert len(batch.observations) == 64
        return [getattr(batch, name)[48:] for name in ("observations", "actions", "next_observations", "dones", "rewards")]

    obs_i, actions_i, next_i, dones_i, rewards_i = imagined_part(ours, 1)  # round(0.25 * 64) = 16 imagined rows, last
    id_of = obs_i[:, 0, 0, 0].long()
    assert ((id_of >= 20) & (id_of < 70)).all()  # only the newest 50 are kept
    assert (next_i[:, 0, 0, 0].long() == id_of + 100).all() and (actions_i[:, 0] == id_of % 4).all()
    assert (dones_i[:, 0] == (id_of % 7 == 0).float()).all() and (rewards_i == 1).all()
    save_to_pkl(tmp_path / "replay.pkl", ours)
    loaded = load_from_pkl(tmp_path / "replay.pkl")
    for a, b in zip(imagined_part(ours, 2), imagined_part(loaded, 2), strict=True):
        assert th.equal(a, b)
    np.random.seed(3)
    a = ours._get_samples(rows)
    np.random.seed(3)
    b = loaded._get_samples(rows)
    assert all(th.equal(x, y) for x, y in zip(a[:5], b[:5], strict=True))
