import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.env_model import EnvironmentModel, Prediction, multi_step_loss, resolve_arch
from sb3_dyna.frames import FrameSpec
from sb3_dyna.trainer import DynamicsTrainer
from tests.helpers import MovingBlockEnv


@pytest.mark.parametrize(
    "space, n_stack, arch",
    [
        (spaces.Box(0, 255, (4, 84, 84), np.uint8), 4, "nature"),
        (spaces.Box(0, 255, (4, 84, 84), np.uint8), 4, "oh2015"),
        (spaces.Box(0, 255, (2, 40, 40), np.uint8), 1, "auto"),  # SB3's FakeImageEnv
        (spaces.Box(0, 255, (6, 37, 51), np.uint8), 3, "nature"),  # odd sizes, 2 channels per frame
        (spaces.Box(0, 1, (4, 10, 10), np.uint8), 1, "auto"),  # MinAtar
        (spaces.Box(-np.inf, np.inf, (8,), np.float32), 2, "auto"),
        (spaces.Discrete(7), 1, "auto"),
    ],
)
def test_model_output_shapes(space, n_stack, arch):
    spec = FrameSpec(space, n_stack)
    # the paper's heads on the bottleneck (vectors default to reading the outcome from the states: outcome_defaults)
    model = EnvironmentModel(spec, n_actions=5, arch=resolve_arch(arch, spec), predict_termination=False, outcome_head="bottleneck")
    obs = th.as_tensor(np.stack([space.sample() for _ in range(3)])).reshape(3, *spec.obs_shape)
    raw, reward, termination = model(spec.to_float(obs), th.zeros(3, max(n_stack - 1, 0)), th.tensor([0, 2, 4]))
    frame = spec.decode(raw)
    assert reward.shape == (3,) and termination is None  # no termination head unless asked for
    assert frame.shape == (3, *spec.frame_shape)
    assert spec.shift(obs, frame).shape == obs.shape


def test_squeezed_fc_path_keeps_the_output_shapes_and_cuts_the_fc_layers():
    """fc_channels: 1x1 convs around the fc layers, whose input shrinks from 32 to 4 channels of 10 x 10 cells."""
    from sb3_dyna.env_model import MODEL_ARCHS, ModelArch

    spec = FrameSpec(spaces.Box(0, 1, (4, 10, 10), np.uint8), 1)
    small = MODEL_ARCHS["small"]
    MODEL_ARCHS["test_fc_4"] = ModelArch(small.convs, small.hidden, small.factor, small.validator_convs, small.skips, fc_channels=4)
    try:
        squeezed, plain = EnvironmentModel(spec, 3, "test_fc_4"), EnvironmentModel(spec, 3, "small")
    finally:
        del MODEL_ARCHS["test_fc_4"]
    assert squeezed.encoder_fc[0].in_features == 4 * 100 and plain.encoder_fc[0].in_features == 32 * 100
    assert squeezed.decoder_in[0].out_features == 4 * 100
    # a preset without it has no extra layers: the state dicts of saved models keep their keys
    assert not any(key.startswith(("squeeze", "unsqueeze")) for key in plain.state_dict())
    obs = th.randint(0, 2, (3, 4, 10, 10), dtype=th.uint8)
    raw = squeezed(spec.to_float(obs), th.zeros(3, 0), th.tensor([0, 1, 2])).frame
    assert raw.shape == plain(spec.to_float(obs), th.zeros(3, 0), th.tensor([0, 1, 2])).frame.shape == (3, 4, 10, 10)


def collect(env, buffer, steps, rng):
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        action = int(rng.integers(3))
        next_obs, reward, terminated, truncated, _ = env.step(action)
        stored = lambda o: np.transpose(o, (2, 0, 1))[None]  # noqa: E731  channel-first, as SB3 stores it
        buffer.add(stored(obs), stored(next_obs), np.array([action]), np.array([reward]), np.array([terminated or truncated]))
        obs = env.reset()[0] if terminated or truncated else next_obs


def k_step_errors(model, spec, windows, horizon):
    """Mean squared pixel error (0..255) of model predictions and of copying the last frame, k steps ahead."""
    obs = th.as_tensor(windows.obs)
    x, last = spec.to_float(obs), obs[:, -spec.frame_size :].float()
    history = th.as_tensor(windows.reward_history)
    model_err, copy_err = [], []
    with th.no_grad():
        for k in range(horizon):
            raw = model(x, history, th.as_tensor(windows.actions[:, k])).frame
            truth = th.as_tensor(windows.next_frames[:, k]).float()
            model_err.append(((spec.decode(raw).float() - truth) ** 2).mean().item())
            copy_err.append(((last - truth) ** 2).mean().item())
            x = spec.shift(x, spec.soft(raw))
    return model_err, copy_err


def test_model_beats_copy_last_frame_on_moving_block():
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    env = MovingBlockEnv(size=24)
    spec = FrameSpec(spaces.Box(0, 255, (1, 24, 24), np.uint8), 1)
    train, held_out = RecentRealBuffer(3000, spec, 1), RecentRealBuffer(600, spec, 1)
    collect(env, train, 3000, rng)
    collect(env, held_out, 600, rng)
    model = EnvironmentModel(spec, 3, "small")
    optimizer = th.optim.Adam(model.parameters(), lr=1e-3)
    trainer = DynamicsTrainer(model, None, optimizer, None, train, th.device("cpu"))
    trainer.train_model(300, 32, 1, 1e-3, rng)
    trainer.train_model(100, 32, 3, 3e-4, rng)
    model_err, copy_err = k_step_errors(model, spec, held_out.sample(256, 3, rng), 3)
    assert model_err[0] < 0.25 * copy_err[0], (model_err, copy_err)  # 1-step
    assert model_err[2] < 0.5 * copy_err[2], (model_err, copy_err)  # 3-step, predictions fed back


@pytest.mark.parametrize("termination_head", [False, True])
def test_multi_step_loss_is_eq4(termination_head):
    """
    L_K = 1/(2K) sum_k (||f_hat - f||^2 + (r_hat - r)^2), checked against a hand computation; a termination
    head adds its binary cross-entropy -[d log p + (1 - d) log(1 - p)] to each step's sum.
    """
    th.manual_seed(0)
    spec = FrameSpec(spaces.Box(-10, 10, (3,), np.float32), 1)
    model = EnvironmentModel(spec, 2, "mlp", predict_termination=termination_head, termination_weight=1.0, outcome_head="bottleneck")
    obs, actions = th.randn(4, 3), th.randint(0, 2, (4, 2))
    rewards, next_frames = th.rand(4, 2), th.randn(4, 2, 3)
    terminations = th.tensor([[False, True], [False, False], [False, True], [False, False]])
    loss, _, _, termination_loss, first_frame = multi_step_loss(model, obs, th.zeros(4, 0), actions, rewards, next_frames, terminations)
    x, expected, expected_termination = obs, 0.0, 0.0
    for k in range(2):
        raw, r, logit = model(x, th.zeros(4, 0), actions[:, k])
        if k == 0:
            th.testing.assert_close(first_frame, raw.detach())  # the one-step prediction lent to the validator
        expected += ((raw - next_frames[:, k]) ** 2).sum(1).mean() + ((r - rewards[:, k]) ** 2).mean()
        if termination_head:
            p, d = th.sigmoid(logit), terminations[:, k].float()
            expected_termination += -(d * th.log(p) + (1 - d) * th.log(1 - p)).mean()
        x = raw
    assert loss.item() == pytest.approx((expected + expected_termination).item() / 4, rel=1e-5)
    assert termination_loss.item() == pytest.approx(float(expected_termination) / 2, rel=1e-5)


def test_termination_weight_multiplies_the_terminal_terms_of_the_cross_entropy():
    """model_termination_weight w: -[w d log p + (1 - d) log(1 - p)], by hand, on a one-step window."""
    th.manual_seed(0)
    spec = FrameSpec(spaces.Box(-10, 10, (3,), np.float32), 1)
    model = EnvironmentModel(spec, 2, "mlp", predict_termination=True, termination_weight=4.0, outcome_head="bottleneck")
    obs, actions, rewards, next_frames = th.randn(6, 3), th.randint(0, 2, (6, 1)), th.rand(6, 1), th.randn(6, 1, 3)
    terminations = th.tensor([[True], [False], [False], [True], [False], [False]])
    termination_loss = multi_step_loss(model, obs, th.zeros(6, 0), actions, rewards, next_frames, terminations).termination
    p, d = th.sigmoid(model(obs, th.zeros(6, 0), actions[:, 0]).termination), terminations[:, 0].float()
    expected = -(4.0 * d * th.log(p) + (1 - d) * th.log(1 - p)).mean()
    assert termination_loss.item() == pytest.approx(expected.item(), rel=1e-5)


def test_a_step_is_sure_when_its_reward_and_termination_are_near_their_values():
    """outcome_margin 0.2: |r - round(r)| <= 0.2 and min(p, 1 - p) <= 0.2; the stored reward is still the rounded one."""
    spec = FrameSpec(spaces.Box(-10, 10, (3,), np.float32), 1)
    model = EnvironmentModel(spec, 2, "mlp", predict_termination=True, round_reward=True, outcome_margin=0.2, outcome_head="bottleneck")
    rewards = th.tensor([0.1, 0.3, 0.85, -0.95, 0.05])
    probabilities = th.tensor([0.05, 0.1, 0.7, 0.99, 0.85])
    model.forward = lambda x, history, actions: Prediction(th.zeros(5, 3), rewards, th.logit(probabilities))
    step = model.imagine_step(th.zeros(5, 3), th.zeros(5, 0), th.zeros(5, dtype=th.long))
    assert step.sure.tolist() == [True, False, False, True, True]
    assert step.reward.tolist() == [0.0, 0.0, 1.0, -1.0, 0.0] and step.terminated.tolist() == [False, False, True, True, True]


def test_pixel_loss_clipped_from_below():
    spec = FrameSpec(spaces.Box(0, 255, (1, 4, 4), np.uint8), 1, frame_loss_clip=15.0)
    target = th.full((1, 1, 4, 4), 100, dtype=th.uint8)
    exact = spec.frame_loss(target.float() / 255, target)
    assert exact.item() == pytest.approx(16 * 15 / 255**2)  # max(0, C) per pixel
    off = spec.frame_loss((target.float() + 10) / 255, target)  # squared error 100 > C on 0..255
    assert off.item() == pytest.approx(16 * 100 / 255**2, rel=1e-4)


@pytest.mark.slow
def test_light_model_beats_copy_last_frame_on_real_ale_frames():
    """
    The CPU-default Atari model on real emulator frames of Freeway (cars crossing at constant speeds: motion
    the frame stack determines), 3,000 random-action steps, 200 1-step then 200 3-step updates at lr 1e-3
    (a test-sized budget; the paper's 1e-4 needs far more updates). Must beat copying the last frame at
    1 and 3 steps on held-out frames (measured: 0.89x and 0.79x of copy-last's error; 160 s beside one other
    training process on the 2 cores).
    """
    from stable_baselines3.common.vec_env import VecTransposeImage

    from sb3_dyna import make_atari_vec_env

    th.manual_seed(0)
    rng = np.random.default_rng(0)
    env = VecTransposeImage(make_atari_vec_env("FreewayNoFrameskip-v4", seed=0))
    spec = FrameSpec(env.observation_space, n_stack=4)
    train, held_out = RecentRealBuffer(3000, spec, 1), RecentRealBuffer(600, spec, 1)
    train.fill_with_random_play(env, 3000, rng)
    held_out.fill_with_random_play(env, 600, rng)
    model = EnvironmentModel(spec, env.action_space.n, resolve_arch("auto", spec))
    assert model.arch_name == "nature"
    trainer = DynamicsTrainer(model, None, th.optim.Adam(model.parameters()), None, train, th.device("cpu"))
    trainer.train_model(200, 32, 1, 1e-3, rng)
    trainer.train_model(200, 32, 3, 1e-3, rng)
    model_err, copy_err = k_step_errors(model, spec, held_out.sample(256, 3, rng), 3)
    assert model_err[0] < 0.95 * copy_err[0], (model_err, copy_err)  # 1-step
    assert model_err[2] < 0.95 * copy_err[2], (model_err, copy_err)  # 3-step, predictions fed back


def test_termination_head_learns_real_terminations_and_reward_rounding_gives_real_values():
    """
    MinAtar Breakout, random play: an episode ends when the ball passes the paddle, which the frame (ball and
    its trail) shows a step ahead. After 1,000 1-step updates the head must rank held-out terminal transitions
    above the others (ROC AUC) and flag most of them at p > 0.5 with few false alarms (recall swings between
    0.8 and 0.99 from one batch order to another, false alarms stay under 1%); without a head no imagined step
    ever ends an episode (the paper's model). Rounded rewards must be right on rows that score, not only on the
    96% that do not.
    """
    from sb3_dyna import make_minatar_env

    th.manual_seed(0)
    rng = np.random.default_rng(0)
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0, max_episode_steps=None)  # every done is a termination
    spec = FrameSpec(env.observation_space, 1)
    train, held_out = RecentRealBuffer(4000, spec, 1), RecentRealBuffer(1500, spec, 1)
    train.fill_with_random_play(env, 4000, rng)
    held_out.fill_with_random_play(env, 1500, rng)
    model = EnvironmentModel(spec, env.action_space.n, "small", predict_termination=True, round_reward=True)
    trainer = DynamicsTrainer(model, None, th.optim.Adam(model.parameters()), None, train, th.device("cpu"))
    trainer.train_model(1000, 32, 1, 1e-3, rng)
    windows = held_out.sample(1500, 1, rng)
    terminal = windows.terminations[:, 0]
    obs, actions = th.as_tensor(windows.obs), th.as_tensor(windows.actions[:, 0])
    with th.no_grad():
        step = model.imagine_step(obs, th.zeros(1500, 0), actions)
        logits = model(spec.to_float(obs), th.zeros(1500, 0), actions).termination.numpy()
    predicted = step.terminated.numpy()
    assert terminal.sum() >= 30  # enough held-out episode ends to judge
    auc = (logits[terminal][:, None] > logits[~terminal][None, :]).mean()
    recall, false_rate = predicted[terminal].mean(), predicted[~terminal].mean()
    assert auc >= 0.97 and recall >= 0.7 and false_rate <= 0.02, (auc, recall, false_rate)
    # a lower termination threshold flags exactly the steps whose probability exceeds it: more of the terminals
    lenient = EnvironmentModel(spec, env.action_space.n, "small", predict_termination=True, termination_threshold=0.2)
    lenient.load_state_dict(model.state_dict())
    with th.no_grad():
        flagged = lenient.imagine_step(obs, th.zeros(1500, 0), actions).terminated.numpy()
    np.testing.assert_array_equal(flagged, 1 / (1 + np.exp(-logits)) > 0.2)
    assert flagged[terminal].mean() >= recall and flagged.sum() > predicted.sum()
    # rounded rewards take the values real clipped rewards take (measured: 85% of scoring rows exact in a full suite
    # run, 60% with this test alone, 99.7% of the others; a model that never predicts a reward gets no scoring row)
    rewards, real = step.reward.numpy(), windows.rewards[:, 0]
    assert set(np.unique(rewards)) <= {-1.0, 0.0, 1.0}
    scoring = real != 0
    assert scoring.sum() >= 20 and (rewards[scoring] == real[scoring]).mean() >= 0.5 and (rewards[~scoring] == 0).mean() >= 0.98
    plain = EnvironmentModel(spec, env.action_space.n, "small")
    assert not plain.imagine_step(th.as_tensor(windows.obs[:8]), th.zeros(8, 0), th.as_tensor(windows.actions[:8, 0])).terminated.any()


def test_outcome_read_from_the_frames_gives_the_reward_of_a_right_frame():
    """
    MinAtar SpaceInvaders, random play: an alien shot scores +1 and vanishes from the next frame. After 1,000 1-step
    updates both models draw about 70% of held-out next frames exactly, but the bottleneck head's rounded reward
    never says +1 (measured: 0 of 103 scoring rows, both seeds tried), while the outcome read from the frames gets
    88-89% of the scoring rows and 99-100% of those whose frame is exact: an exact imagined row then carries its reward.
    """
    from sb3_dyna import make_minatar_env

    env = make_minatar_env("MinAtar/SpaceInvaders-v1", seed=0, max_episode_steps=None)
    spec = FrameSpec(env.observation_space, 1)
    rng = np.random.default_rng(0)
    train, held_out = RecentRealBuffer(4000, spec, 1), RecentRealBuffer(1500, spec, 1)
    train.fill_with_random_play(env, 4000, rng)
    held_out.fill_with_random_play(env, 1500, rng)
    windows = held_out.sample(1500, 1, np.random.default_rng(1), replace=False)
    real, scoring = windows.rewards[:, 0], windows.rewards[:, 0] != 0
    assert scoring.sum() >= 50
    right = {}
    for head in ("frames", "bottleneck"):
        th.manual_seed(0)
        model = EnvironmentModel(spec, env.action_space.n, "small", predict_termination=True, round_reward=True, outcome_head=head)
        trainer = DynamicsTrainer(model, None, th.optim.Adam(model.parameters()), None, train, th.device("cpu"))
        trainer.train_model(1000, 32, 1, 1e-3, np.random.default_rng(0))
        with th.no_grad():
            step = model.imagine_step(th.as_tensor(windows.obs), th.zeros(1500, 0), th.as_tensor(windows.actions[:, 0]))
        rewards = step.reward.numpy()
        exact = spec.frames_match(step.frame, th.as_tensor(windows.next_frames[:, 0])).numpy()
        assert set(np.unique(rewards)) <= {-1.0, 0.0, 1.0} and exact.mean() >= 0.5, (head, exact.mean())
        right[head] = ((rewards == real)[scoring].mean(), (rewards == real)[scoring & exact].mean(), (rewards == 0)[~scoring].mean())
    assert right["frames"][0] >= 0.75 and right["frames"][1] >= 0.95 and right["frames"][2] >= 0.98, right
    assert right["bottleneck"][0] <= 0.2, right  # the reason for the frames head


def test_the_outcome_network_learns_at_its_own_rate_while_the_curriculum_moves_the_frame_model():
    """DynaDQN's model optimizer: two groups that split the parameters; a training round at the curriculum's rate
    changes the frame model's group only, and both groups' weights move."""
    from sb3_dyna import DynaDQN, make_minatar_env

    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env("MinAtar/Breakout-v1", seed=0),
        model_outcome_head="frames",
        model_outcome_learning_rate=1e-3,
        model_learning_rate=(1e-4, 1e-5, 1e-5),
        seed=0,
    )
    groups = model.env_model_optimizer.param_groups
    outcome = {id(p) for p in model.env_model.outcome.parameters()}
    assert [len(g["params"]) for g in groups] == [len(list(model.env_model.parameters())) - len(outcome), len(outcome)]
    assert {id(p) for p in groups[1]["params"]} == outcome and [g["lr"] for g in groups] == [1e-4, 1e-3]
    model.recent_buffer.fill_with_random_play(make_minatar_env("MinAtar/Breakout-v1", seed=1), 200, np.random.default_rng(0))
    before = [[p.detach().clone() for p in g["params"]] for g in groups]
    model.trainer.train_model(1, 8, 1, 1e-5, np.random.default_rng(0))
    assert [g["lr"] for g in groups] == [1e-5, 1e-3]
    assert all(any(not th.equal(a, p) for a, p in zip(old, g["params"], strict=True)) for old, g in zip(before, groups, strict=True))
