import numpy as np
import pytest
import torch as th
from PIL import Image

from sb3_dyna import DynaDQN, make_minatar_env
from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.frames import FrameSpec
from sb3_dyna.visualize import (
    EpisodeContext,
    draw_outcomes,
    imagine_beside_real,
    rollout_beside_real,
    save_gif,
    save_outcomes,
    save_strip,
)
from tests.conftest import FAST_DYNA


@pytest.fixture(scope="module")
def model():
    return DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1", seed=0), seed=0, **FAST_DYNA).learn(300)


def test_strip_and_gif_compare_with_the_real_environment(model, tmp_path):
    result = imagine_beside_real(model, make_minatar_env("MinAtar/Breakout-v1", seed=1), horizon=5, warmup_steps=3)
    assert 1 <= len(result.real) <= 5 and result.real.shape == result.imagined.shape
    assert ((0 <= result.scores) & (result.scores <= 1)).all()
    expected = ((result.real.astype(float) - result.imagined) ** 2).reshape(len(result.real), -1).mean(1)
    np.testing.assert_allclose(result.squared_error, expected)
    png = save_strip(result, tmp_path / "strip.png")
    gif = save_gif(result, tmp_path / "strip.gif")
    assert Image.open(png).size[0] > 100 and Image.open(gif).n_frames == len(result.real)


def warmed_up(model, seed, steps=3):
    env = DynaDQN._wrap_env(make_minatar_env("MinAtar/Breakout-v1", seed=seed), verbose=0, monitor_wrapper=False)
    obs = env.reset()
    for _ in range(steps):
        obs, _, _, _ = env.step(model.predict(obs, deterministic=True)[0])
    return env, obs


def test_real_frames_are_the_emulator_replaying_the_actions(model):
    env, obs = warmed_up(model, seed=4)
    result = rollout_beside_real(model, env, obs, horizon=6, epsilon=0.5, rng=np.random.default_rng(1))
    replay, _ = warmed_up(model, seed=4)  # same seed, same greedy warm-up: the same emulator state
    for action, real in zip(result.actions, result.real, strict=True):
        obs, _, dones, infos = replay.step(np.array([action]))
        truth = infos[0]["terminal_observation"] if dones[0] else obs[0]
        np.testing.assert_array_equal(real, truth)


def test_drawn_outcomes_hold_the_real_step_and_a_deterministic_model_draws_one(model, tmp_path):
    """From the state a greedy warm-up reaches, the emulator's 64 redraws hold the step the real environment then
    takes (the same seed and actions reach the same state); Breakout draws nothing but the sticky action, so at
    most two outcomes; a deterministic model draws one frame every time."""
    drawn = draw_outcomes(model, make_minatar_env("MinAtar/Breakout-v1", seed=4), draws=64, warmup_steps=3)
    replay, _ = warmed_up(model, seed=4)
    obs, reward, dones, infos = replay.step(np.array([drawn.action]))
    frame = infos[0]["terminal_observation"] if dones[0] else obs[0]
    game = {(o.frame.tobytes(), o.reward, o.terminated): o.share for o in drawn.emulator}
    assert (frame.astype(np.uint8).tobytes(), float(np.clip(reward[0], -1, 1)), bool(dones[0])) in game
    assert 1 <= len(game) <= 2 and sum(game.values()) == pytest.approx(1.0)
    assert len(drawn.model) == 1 and drawn.model[0].count == 64  # one frame, every draw
    assert drawn.channel_names == ["paddle", "ball", "trail", "brick"]
    assert Image.open(save_outcomes(drawn, tmp_path / "outcomes.png")).size[0] > 100


def test_epsilon_one_takes_the_rng_actions(model):
    env, obs = warmed_up(model, seed=2)
    result = rollout_beside_real(model, env, obs, horizon=8, epsilon=1.0, rng=np.random.default_rng(7))
    draws = np.random.default_rng(7)
    expected = [(draws.random(), int(draws.integers(model.action_space.n)))[1] for _ in result.actions]
    assert list(result.actions) == expected


def test_episode_context_is_what_the_recent_buffer_gives_a_model_with_memory():
    """Pictures of a model with memory start from the context a played episode kept: the same last frames, previous
    action and episode step as the recent buffer's windows of the same steps, across episode ends."""
    env = DynaDQN._wrap_env(make_minatar_env("MinAtar/Breakout-v1", seed=5), verbose=0, monitor_wrapper=False)
    spec = FrameSpec(env.observation_space)
    buffer = RecentRealBuffer(200, spec, n_envs=1)
    context = EpisodeContext(spec, frames=3)
    rng = np.random.default_rng(0)
    obs = env.reset()
    context.reset(obs)
    ends = 0
    for row in range(60):
        action = np.array([rng.integers(env.action_space.n)])
        tracked = context.windows(th.device("cpu"))
        next_obs, rewards, dones, infos = env.step(action)
        true_next = infos[0]["terminal_observation"][None] if dones[0] else next_obs
        buffer.add(obs, true_next, action, rewards, dones)
        stored = buffer._windows(np.array([row]), np.array([0]), 1, context_frames=3)
        np.testing.assert_array_equal(tracked.history.numpy(), stored.history)
        assert int(tracked.previous_actions) == int(stored.previous_actions[0])
        assert int(tracked.episode_steps) == int(stored.episode_steps[0])
        context.step(int(action[0]), next_obs, bool(dones[0]))
        obs, ends = next_obs, ends + int(dones[0])
    assert ends >= 2  # random Breakout episodes last about 9 steps: the resets were crossed
