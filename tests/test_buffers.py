import numpy as np
import pytest
from gymnasium import spaces

from sb3_dyna.buffers import DynaReplayBuffer, RecentRealBuffer
from sb3_dyna.frames import FrameSpec

OBS = spaces.Box(0, 255, (2, 3, 3), np.uint8)


def imagined_batch(n, start=0):
    obs = np.arange(start, start + n, dtype=np.uint8)[:, None, None, None] * np.ones((1, 2, 3, 3), np.uint8)
    return obs, obs + 100, np.arange(n) % 3, np.linspace(-1, 1, n).astype(np.float32)


@pytest.mark.parametrize("n_envs", [1, 2, 3])
def test_add_imagined_wraps_around(n_envs):
    buffer = DynaReplayBuffer(5 * n_envs, OBS, spaces.Discrete(3), device="cpu", n_envs=n_envs)  # 5 rows
    real = np.full((n_envs, 2, 3, 3), 250, np.uint8)
    for _ in range(3):  # rows 0..2 real
        buffer.add(real, real, np.zeros((n_envs, 1)), np.ones(n_envs), np.zeros(n_envs), [{}] * n_envs)
    obs, next_obs, actions, rewards = imagined_batch(5 * n_envs - 1)  # 4 whole rows; the rest dropped
    assert buffer.add_imagined(obs, next_obs, actions, rewards) == 4 * n_envs
    rows = [3, 4, 0, 1]  # circular
    assert buffer.pos == 2 and buffer.full
    for i, row in enumerate(rows):
        cells = slice(i * n_envs, (i + 1) * n_envs)
        np.testing.assert_array_equal(buffer.observations[row], obs[cells])
        np.testing.assert_array_equal(buffer.next_observations[row], next_obs[cells])
        np.testing.assert_array_equal(buffer.actions[row, :, 0], actions[cells])
        np.testing.assert_allclose(buffer.rewards[row], rewards[cells])
        assert buffer.imagined[row] and not buffer.dones[row].any()
    assert not buffer.imagined[2] and (buffer.observations[2] == 250).all()  # the real row that survived
    assert buffer.observations.dtype == np.uint8
    # a real add after injection overwrites the mark of its row
    buffer.add(real, real, np.zeros((n_envs, 1)), np.ones(n_envs), np.zeros(n_envs), [{}] * n_envs)
    assert not buffer.imagined[2] and buffer.pos == 3


def test_imagined_fraction_of_sampled_batches():
    buffer = DynaReplayBuffer(100, OBS, spaces.Discrete(3), device="cpu")
    real = np.zeros((1, 2, 3, 3), np.uint8)
    for _ in range(25):
        buffer.add(real, real, np.zeros((1, 1)), np.ones(1), np.zeros(1), [{}])
    buffer.add_imagined(*imagined_batch(75))
    np.random.seed(0)
    for _ in range(50):
        buffer.sample(64)
    assert buffer.pop_imagined_fraction() == pytest.approx(0.75, abs=0.03)
    assert buffer.pop_imagined_fraction() is None


@pytest.mark.parametrize("n_envs", [1, 2])
def test_the_proportional_mix_samples_as_the_shared_buffer_does_and_holds_the_same_transitions(n_envs):
    """DynaDQN's default: apart, each batch row drawn uniformly from all stored transitions, as in the shared buffer."""
    shared = DynaReplayBuffer(200, OBS, spaces.Discrete(3), device="cpu", n_envs=n_envs)
    apart = DynaReplayBuffer(200, OBS, spaces.Discrete(3), device="cpu", n_envs=n_envs)
    apart.use_imagined_buffer(capacity=100, batch_fraction="proportional")
    real = np.full((n_envs, 2, 3, 3), 250, np.uint8)
    for buffer in (shared, apart):
        for _ in range(25):
            buffer.add(real, real, np.zeros((n_envs, 1)), np.ones(n_envs), np.zeros(n_envs), [{}] * n_envs)
        obs, next_obs, actions, rewards = imagined_batch(50)
        assert buffer.add_imagined(obs, next_obs, actions, rewards, np.arange(50) % 7 == 0) == 50
    for x, y in zip(shared.stored_imagined(), apart.stored_imagined(), strict=True):
        np.testing.assert_array_equal(x, y)
    assert apart.size() == 25 and not apart.imagined.any()  # the real rows all kept
    np.random.seed(0)
    expected = 50 / (50 + 25 * n_envs)
    for buffer in (shared, apart):
        for _ in range(200):
            buffer.sample(64)
        assert buffer.pop_imagined_fraction() == pytest.approx(expected, abs=0.015)


@pytest.mark.parametrize("n_envs", [1, 2])
def test_a_separate_imagined_buffer_keeps_real_rows_and_mixes_a_set_fraction(n_envs):
    buffer = DynaReplayBuffer(40, OBS, spaces.Discrete(3), device="cpu", n_envs=n_envs)  # 20 rows of n_envs = 2
    buffer.use_imagined_buffer(capacity=30, batch_fraction=0.25)
    real = np.full((n_envs, 2, 3, 3), 250, np.uint8)
    buffer.add(real, real, np.zeros((n_envs, 1)), np.ones(n_envs), np.zeros(n_envs), [{}] * n_envs)
    np.random.seed(0)
    assert (buffer.sample(32).observations == 250).all()  # nothing imagined yet: real rows only
    for _ in range(9):
        buffer.add(real, real, np.zeros((n_envs, 1)), np.ones(n_envs), np.zeros(n_envs), [{}] * n_envs)
    before = buffer.observations.copy()
    obs, next_obs, actions, rewards = imagined_batch(45)  # more than the 30 it keeps: the newest 30 stay
    dones = np.arange(45) % 5 == 0
    assert buffer.add_imagined(obs, next_obs, actions, rewards, dones) == 30
    np.testing.assert_array_equal(buffer.observations, before)  # no real row touched
    assert buffer.pos == 10 % buffer.buffer_size and not buffer.imagined.any()
    assert sorted(buffer.imagined_store.observations[:, 0, 0, 0]) == list(range(15, 45))
    buffer.pop_imagined_fraction()
    for _ in range(20):
        batch = buffer.sample(32)
        is_imagined = (batch.observations != 250).flatten(1).any(1)
        assert len(batch.observations) == 32 and int(is_imagined.sum()) == 8  # round(0.25 * 32), every batch
        # each imagined row is a stored transition, its parts kept together
        ids = batch.observations[is_imagined][:, 0, 0, 0].long()
        assert (batch.next_observations[is_imagined][:, 0, 0, 0].long() == ids + 100).all()
        assert (batch.dones[is_imagined][:, 0] == (ids % 5 == 0).float()).all()
        assert (batch.actions[is_imagined][:, 0] == ids % 3).all()
    assert buffer.pop_imagined_fraction() == pytest.approx(0.25)


def test_optimize_memory_usage_needs_imagined_transitions_apart():
    buffer = DynaReplayBuffer(10, OBS, spaces.Discrete(3), device="cpu", optimize_memory_usage=True, handle_timeout_termination=False)
    with pytest.raises(ValueError, match="use_imagined_buffer"):
        buffer.add_imagined(*imagined_batch(4))
    buffer.use_imagined_buffer(10, 0.5)
    assert buffer.add_imagined(*imagined_batch(4)) == 4


def test_recent_buffer_windows_stay_inside_episodes():
    spec = FrameSpec(spaces.Box(0, 255, (1, 2, 2), np.uint8), 1)
    buffer = RecentRealBuffer(40, spec, n_envs=2)
    t = 0
    for step in range(70):  # wraps around; episodes of length 7 in env 0 and 5 in env 1
        obs = np.array([[[[t % 256]]], [[[t % 256]]]], np.uint8) * np.ones((2, 1, 2, 2), np.uint8)
        dones = np.array([step % 7 == 6, step % 5 == 4])
        buffer.add(obs, obs + 1, np.array([step, step]), np.array([1.0, -2.0]), dones)
        t += 1
    rows, envs = buffer.valid_starts(3)
    episode_len = np.where(envs == 0, 7, 5)
    steps = buffer.steps[rows, envs]
    assert ((steps % episode_len) + 2 < episode_len).all()  # the 3 transitions end inside the episode
    assert (steps >= 70 - buffer.capacity).all()  # nothing overwritten
    windows = buffer.sample(500, 3, np.random.default_rng(0))
    assert (np.diff(windows.actions, axis=1) == 1).all()  # consecutive steps
    assert windows.rewards.min() == -1.0  # clipped
    assert buffer.sample(4, buffer.capacity + 1, np.random.default_rng(0)) is None


def test_random_play_records_real_ends_and_keeps_time_limits_apart_from_terminations():
    """fill_with_random_play on MinAtar Breakout with a 12-step limit: both kinds of end occur; only terminations are
    marked as such, and each episode's last next frame is the true last frame, not the reset's first."""
    from sb3_dyna import make_minatar_env

    env = make_minatar_env("MinAtar/Breakout-v1", seed=0, max_episode_steps=12)
    spec = FrameSpec(env.observation_space, 1)
    buffer = RecentRealBuffer(600, spec, 1)
    buffer.fill_with_random_play(env, 600, np.random.default_rng(0))
    episode_ids = buffer.episode_ids[:, 0]
    last = np.append(episode_ids[1:] != episode_ids[:-1], False)  # the last row of every complete episode
    _, first, lengths = np.unique(episode_ids, return_index=True, return_counts=True)
    truncated = np.zeros_like(last)
    truncated[(first + lengths - 1)[lengths == 12]] = True  # the limit cut these after 12 steps
    truncated &= last
    assert truncated.sum() > 0 and (last & ~truncated).sum() > 0
    np.testing.assert_array_equal(buffer.terminations[:, 0][last], ~truncated[last])
    assert not buffer.terminations[:, 0][~last][:-1].any()
    # a true last frame differs from the next episode's first (the ball restarts at the top)
    assert (buffer.next_frames[:, 0][last] != buffer.obs[1:, 0][last[:-1]]).any(axis=(1, 2, 3)).mean() > 0.9


def test_recent_buffer_gives_each_window_the_frames_before_it_and_its_episode_step():
    """A frame shows its global step; the history must be the steps before the window's start, in the same episode
    (the earliest available frame repeated before it), and the episode step the start's offset into its episode, also
    where the circular buffer has wrapped."""
    spec = FrameSpec(spaces.Box(0, 255, (1, 2, 2), np.uint8), 1)
    buffer = RecentRealBuffer(40, spec, n_envs=2)
    lengths = np.array([7, 5])
    for step in range(70):
        obs = np.full((2, 1, 2, 2), step, np.uint8)
        buffer.add(obs, obs + 1, np.array([step, step]), np.zeros(2), step % lengths == lengths - 1)
    windows = buffer.sample(400, 2, np.random.default_rng(0), context_frames=3)
    start = windows.obs[:, 0, 0, 0].astype(int)
    assert windows.history.shape == (400, 3, 1, 2, 2) and windows.episode_steps.shape == (400,)
    # the start step's offset into its episode is one of the two envs' (the frames do not say which env)
    offsets = np.stack([start % lengths[0], start % lengths[1]])
    assert ((windows.episode_steps == offsets[0]) | (windows.episode_steps == offsets[1])).all()
    # each history frame is the step `back` before the start, clamped at the episode's first step and at the oldest
    # step still stored (70 steps into 20 rows per env: step 50)
    for back in (1, 2, 3):
        expected = np.maximum(start - np.minimum(back, windows.episode_steps), 70 - buffer.capacity)
        assert (windows.history[:, 3 - back, 0, 0, 0] == expected).all(), back
    assert (windows.episode_steps == 0).any() and (windows.episode_steps >= 3).any()  # both cases were drawn
    assert buffer.sample(4, 2, np.random.default_rng(0)).history is None  # only when asked for
