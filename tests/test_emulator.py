"""The emulator (perfect model, ground truth) against MinAtar itself."""

from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import VecFrameStack

from sb3_dyna import DynaDQN, make_atari_vec_env, make_minatar_env
from sb3_dyna.emulator import MinAtarEmulator, make_emulator
from sb3_dyna.env_model import EnvironmentModel, ImaginedStep, Prediction
from sb3_dyna.frames import FrameSpec
from sb3_dyna.planner import Planner

# stated bound of the emulator's memory per recent transition (MinAtar Breakout measures about 6.7 KB)
SNAPSHOT_BYTES_BOUND = 8 * 1024


class LinearQ(th.nn.Module):
    """A random linear Q-network on the flattened observation: actions that depend on the state."""

    def __init__(self, spec, n_actions):
        super().__init__()
        self.linear = th.nn.Linear(int(np.prod(spec.obs_shape)), n_actions)

    def forward(self, obs):
        return self.linear(obs.float().flatten(1))


class CopyLastFrame(th.nn.Module):
    """The copy-last-frame model: binary logits that reproduce the newest frame, reward 0."""

    imagine_step = EnvironmentModel.imagine_step
    step, start = EnvironmentModel.step, EnvironmentModel.start  # the WorldModel interface the planner steps
    outcome = None  # reward and termination come from forward()
    round_reward = False
    outcome_margin = None

    def __init__(self, spec):
        super().__init__()
        self.spec = spec
        self.dummy = th.nn.Parameter(th.zeros(1))

    def forward(self, x, reward_history, actions):
        return Prediction(10.0 * (2.0 * x - 1.0), th.zeros(len(x)), None)


def play(env, steps, rng):
    """Random real steps of a 1-env VecEnv; returns (obs, snapshots before each step, actions, next obs, rewards, dones)."""
    emulator = make_emulator(env)
    obs = env.reset()
    record = []
    for _ in range(steps):
        snapshot = emulator.snapshot(0)
        action = rng.integers(env.action_space.n, size=1)
        next_obs, reward, done, infos = env.step(action)
        terminal = infos[0].get("terminal_observation", next_obs[0]) if done[0] else next_obs[0]
        record.append((obs[0], snapshot, int(action[0]), terminal, float(reward[0]), bool(done[0])))
        obs = next_obs
    return emulator, record


@pytest.mark.parametrize("game", ["Breakout", "Asterix", "Seaquest"])
def test_restored_snapshot_replays_the_real_environment(game):
    """A restored snapshot stepped with the real actions gives the real next frames, rewards and terminals."""
    env = make_minatar_env(f"MinAtar/{game}-v1", seed=3)
    emulator, record = play(env, 300, np.random.default_rng(0))
    assert any(done for *_, done in record) or game == "Seaquest"  # episode ends are part of what is replayed
    for start in (0, 57, 150):
        state = emulator.restore(record[start][1])
        for _obs, _, action, next_obs, reward, done in record[start : start + 20]:
            step = emulator.step([state], np.array([action]))
            assert np.array_equal(step.frames[0], next_obs)
            assert step.rewards[0] == reward and step.terminated[0] == done
            if done:
                break


def test_emulator_rollouts_replay_in_a_fresh_copy():
    """Planning with the emulator: every injected transition is what a fresh copy of its start state gives."""
    th.manual_seed(0)  # the Q-network's initial weights pick the actions: not whatever an earlier test left in torch's generator
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    emulator, record = play(env, 200, np.random.default_rng(1))
    spec = FrameSpec(env.observation_space)
    q_net = LinearQ(spec, env.action_space.n)
    planner = Planner(spec, None, None, q_net, env.action_space.n, 10, 0.8, 0.25, emulator=emulator)
    starts = [record[i] for i in range(0, 200, 7)]
    imagined = planner.rollout(
        np.stack([s[0] for s in starts]),
        np.zeros((len(starts), 0), np.float32),
        np.zeros(len(starts), np.int64),
        0.5,
        np.random.default_rng(2),
        [s[1] for s in starts],
    )
    assert imagined.dones.any() and len(imagined.actions) > 5 * len(starts)  # rollouts end at real terminations
    for rollout in range(len(starts)):
        rows = np.flatnonzero(imagined.rollouts == rollout)
        assert np.array_equal(imagined.obs[rows[0]], starts[rollout][0])
        fresh = MinAtarEmulator(env).restore(starts[rollout][1])
        for row in rows:
            step = emulator.step([fresh], imagined.actions[row : row + 1])
            assert np.array_equal(imagined.next_obs[row], step.frames[0])
            assert imagined.rewards[row] == step.rewards[0] and imagined.dones[row] == step.terminated[0]
        assert imagined.dones[rows[-1]] or len(rows) == 10  # a rollout stops only at a termination or at K


def test_ground_truth_acceptance_equals_lockstep_labels():
    """
    A model that copies the last frame (right on Freeway's quiet steps), accepted by ground truth:
    each rollout's accepted prefix is exactly the prefix of frames that equal a lockstep emulator's, and
    the validator's precision/recall counts agree with labels computed here.
    """
    env = make_minatar_env("MinAtar/Freeway-v1", seed=0)
    emulator, record = play(env, 300, np.random.default_rng(3))
    spec = FrameSpec(env.observation_space)
    model = CopyLastFrame(spec)
    q_net = LinearQ(spec, env.action_space.n)
    planner = Planner(spec, model, None, q_net, env.action_space.n, 6, 0.8, 0.0, emulator=emulator, ground_truth_acceptance=True)
    starts = [record[i] for i in range(0, 300, 3)]
    obs = np.stack([s[0] for s in starts])
    imagined = planner.rollout(
        obs, np.zeros((len(starts), 0), np.float32), np.zeros(len(starts), np.int64), 0.0, np.random.default_rng(4), [s[1] for s in starts]
    )
    lengths = imagined.rollout_lengths
    assert 0 < lengths.sum() and (lengths == 0).any() and (lengths > 0).any()  # a mix: the test can tell
    label_lengths = []
    with th.inference_mode():
        for rollout, start in enumerate(starts):
            state, fresh = th.as_tensor(start[0][None]), emulator.restore(start[1])
            label_length = 0
            for _ in range(6):  # the greedy action (epsilon 0, no sticky), the model's frame, the emulator's frame
                action = q_net(state).argmax(1)
                frame = model.imagine_step(state, th.zeros(1, 0), action).frame
                true = emulator.step([fresh], action.numpy())
                if not np.array_equal(frame[0].numpy(), true.frames[0]):
                    break
                label_length += 1
                if true.terminated[0]:
                    break
                state = frame
            assert lengths[rollout] == label_length
            label_lengths.append(label_length)
    assert imagined.truth.injected_correct == imagined.truth.injected == lengths.sum()

    # the same rollouts judged by a validator that accepts every frame: all m * K frames judged and accepted,
    # the correct ones are the labelled prefixes, so precision = sum(labels) / (m K) and recall = 1
    accept_all = type("AcceptAll", (), {"probability": lambda self, context, frame, actions: th.full((len(frame),), 0.9)})()
    judged = Planner(spec, model, accept_all, q_net, env.action_space.n, 6, 0.8, 0.0, emulator=emulator)
    truth = judged.rollout(
        obs, np.zeros((len(starts), 0), np.float32), np.zeros(len(starts), np.int64), 0.0, np.random.default_rng(4), [s[1] for s in starts]
    ).truth
    assert truth.judged == truth.accepted == 6 * len(starts)
    assert truth.correct == truth.accepted_correct == sum(label_lengths)
    assert truth.precision == pytest.approx(sum(label_lengths) / (6 * len(starts))) and truth.recall == 1.0


class RightFramesNoOutcomes(th.nn.Module):
    """A model whose frames are the emulator's (looked up from a recorded greedy run; a blank frame past its end)
    but whose reward is always ``reward`` (0: never scores) and which never predicts a termination: right frames,
    wrong outcomes, what a frame validator cannot see."""

    def __init__(self, spec, table, reward=0.0):
        super().__init__()
        self.spec, self.table, self.reward = spec, table, reward
        self.dummy = th.nn.Parameter(th.zeros(1))

    step, start = EnvironmentModel.step, EnvironmentModel.start  # the WorldModel interface, over imagine_step below

    def imagine_step(self, state, reward_history, actions):
        blank = np.zeros_like(self.spec.newest(state)[0].numpy())
        frames = th.as_tensor(np.stack([self.table.get((s.tobytes(), int(a)), blank) for s, a in zip(state.numpy(), actions, strict=True)]))
        zeros = th.zeros(len(state))
        rewards = th.full((len(state),), self.reward)
        return ImaginedStep(frames, rewards, self.spec.shift(state, frames), reward_history, zeros.bool(), ~zeros.bool())


def test_transition_ground_truth_rejects_wrong_rewards_and_terminations():
    """
    With every frame right and every outcome wrong (reward 0, never done), frame ground truth injects rows whose real
    reward was not 0 or that ended the episode; transition ground truth stops each rollout just before the first such
    step, at exactly the length a greedy emulator run gives. A model that scores on every step has every injected
    row rewarded, and exactly those whose real step scored right.
    """
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    emulator, record = play(env, 300, np.random.default_rng(3))
    spec = FrameSpec(env.observation_space)
    q_net = LinearQ(spec, env.action_space.n)
    horizon, runs = 8, []
    with th.inference_mode():  # the greedy emulator run of each start: the model's frames and the labels
        for start in record[::3]:
            state, game, length, ended, steps = th.as_tensor(start[0][None]), emulator.restore(start[1]), 0, False, []
            for _ in range(horizon):
                action = q_net(state).argmax(1)
                true = emulator.step([game], action.numpy())
                steps.append(((state[0].numpy().tobytes(), int(action[0])), true.frames[0], float(np.clip(true.rewards[0], -1, 1))))
                ended = ended or true.rewards[0] != 0 or true.terminated[0]
                length += not ended
                if true.terminated[0]:
                    break
                state = spec.shift(state, th.as_tensor(true.frames))
            runs.append((start, steps, length))
    # MinAtar's state is more than its frame (a key can lead to two frames): keep the starts a table can serve
    frames_of = {}
    for _, steps, _ in runs:
        for key, frame, _ in steps:
            frames_of.setdefault(key, set()).add(frame.tobytes())
    runs = [run for run in runs if all(len(frames_of[key]) == 1 for key, _, _ in run[1])]
    assert len(runs) > 50
    starts, expected = [run[0] for run in runs], [run[2] for run in runs]
    table = {key: frame for _, steps, _ in runs for key, frame, _ in steps}
    model = RightFramesNoOutcomes(spec, table)
    obs, history = np.stack([s[0] for s in starts]), np.zeros((len(starts), 0), np.float32)
    results = {}
    for mode in ("frame", "transition"):
        planner = Planner(spec, model, None, q_net, env.action_space.n, horizon, 0.8, 0.0, emulator=emulator, ground_truth_acceptance=mode)
        results[mode] = planner.rollout(
            obs, history, np.zeros(len(starts), np.int64), 0.0, np.random.default_rng(4), [s[1] for s in starts]
        )
    frame, transition = results["frame"].truth, results["transition"].truth
    assert frame.injected_correct == frame.injected  # every frame right ...
    assert frame.injected_reward_error > 0 and frame.injected_past_terminal > 0  # ... and outcomes wrong: the test can tell
    assert list(results["transition"].rollout_lengths) == expected
    assert transition.injected_reward_error == 0 and transition.injected_past_terminal == 0
    assert 0 < transition.injected < frame.injected
    assert frame.injected_rewarded == transition.injected_rewarded == 0  # a model that never scores has no rewarded rows
    scorer = RightFramesNoOutcomes(spec, table, reward=1.0)
    planner = Planner(spec, scorer, None, q_net, env.action_space.n, horizon, 0.8, 0.0, emulator=emulator, ground_truth_acceptance="frame")
    scoring = planner.rollout(obs, history, np.zeros(len(starts), np.int64), 0.0, np.random.default_rng(4), [s[1] for s in starts]).truth
    real_rewards = [reward for _, steps, _ in runs for _, _, reward in steps]  # every step of every run is injected
    assert scoring.injected == len(real_rewards) == scoring.injected_rewarded
    assert 0 < scoring.injected_rewarded_correct == sum(r == 1.0 for r in real_rewards) < scoring.injected


def test_snapshot_memory_per_recent_transition_is_bounded(memory_logger):
    """A full recent buffer of emulator snapshots: measured bytes per transition under the stated bound."""
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    model = DynaDQN("MinAtarPolicy", env, planning_model="emulator", recent_buffer_size=600, learning_starts=700, buffer_size=1000, seed=0)
    model.set_logger(memory_logger)
    model.learn(800)  # fills the recent buffer and wraps around
    assert len(model.recent_buffer) == 600
    per_transition = model.recent_buffer.snapshot_bytes() / len(model.recent_buffer)
    assert 1000 < per_transition < SNAPSHOT_BYTES_BOUND


def test_emulator_planning_needs_an_emulator():
    """Bad input names the setting: an environment with no known emulator, and ground truth without a model."""
    with pytest.raises(TypeError, match="emulator_class"):
        DynaDQN("MlpPolicy", "FrozenLake-v1", planning_model="emulator")
    with pytest.raises(ValueError, match="ground_truth_acceptance"):
        DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), planning_model="emulator", ground_truth_acceptance=True)
    with pytest.raises(ValueError, match=r"ground_truth_acceptance='reward'.*'transition'"):
        DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), ground_truth_acceptance="reward")
    with pytest.raises(ValueError, match="planning_model"):
        DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), planning_model="oracle")


def test_minatar_frame_stack_on_the_last_axis_is_refused():
    """VecFrameStack stacks MinAtar's channel-first frames on the last axis: refused, with what to do instead."""
    env = VecFrameStack(make_minatar_env("MinAtar/Breakout-v1"), n_stack=4)
    assert env.observation_space.shape == (4, 10, 40)
    with pytest.raises(ValueError, match="channels_order='first'"):
        DynaDQN("MinAtarPolicy", env)


def test_emulator_planning_saves_loads_and_continues(tmp_path, memory_logger):
    """The ceiling has no model to save; after load the emulator is attached again and planning goes on."""
    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    settings = dict(
        planning_model="emulator",
        learning_starts=200,
        model_learning_starts=200,
        planning_freq=100,
        n_rollouts=8,
        buffer_size=2000,
        recent_buffer_size=500,
        train_freq=1,
        imagined_train_freq=1,
        seed=0,
    )
    model = DynaDQN("MinAtarPolicy", env, **settings)
    model.set_logger(memory_logger)
    model.learn(400)
    assert model.env_model is None and model._n_imagined > 0
    model.save(tmp_path / "ceiling")
    loaded = DynaDQN.load(tmp_path / "ceiling", env=make_minatar_env("MinAtar/Breakout-v1", seed=1))
    assert loaded.planning_model == "emulator" and loaded._n_imagined == model._n_imagined
    loaded.set_logger(memory_logger)
    loaded.learn(300, reset_num_timesteps=False)
    assert loaded._n_imagined > model._n_imagined  # planned again, from snapshots of the new environment
    assert loaded._n_updates > model._n_updates


@pytest.mark.parametrize("game", ["Pong", "Breakout"])
def test_ale_snapshot_replays_the_real_atari_environment(game):
    """
    ALE behind AtariWrapper: a restored snapshot stepped with the real actions gives the real rewards and
    terminations (lost lives included) and the real 84 x 84 frames, except the frame of a terminal step
    (MaxAndSkipEnv pools a stale buffer there). Planning leaves the live console as it was: the real run
    with emulator steps in between equals the one without.
    """
    env, twin = (make_atari_vec_env(f"{game}NoFrameskip-v4", seed=0) for _ in range(2))
    emulator = make_emulator(env)
    env.reset(), twin.reset()
    rng, record, terminal_steps = np.random.default_rng(0), [], 0
    for _ in range(300):
        snapshot = emulator.snapshot(0)
        action = rng.integers(env.action_space.n, size=1)
        emulator.step([emulator.restore(snapshot)] * 2, np.array([0, 1]))  # planning in between real steps
        next_obs, reward, done, infos = env.step(action)
        twin_obs, twin_reward, twin_done, _ = twin.step(action)
        assert np.array_equal(next_obs, twin_obs) and reward[0] == twin_reward[0] and done[0] == twin_done[0]
        newest = (infos[0]["terminal_observation"] if done[0] else next_obs[0])[..., -1]
        record.append((snapshot, int(action[0]), newest, float(reward[0]), bool(done[0])))
    for start in range(0, 290, 10):
        state = emulator.restore(record[start][0])
        for _, action, frame, reward, done in record[start : start + 10]:
            step = emulator.step([state], np.array([action]))
            assert step.rewards[0] == reward and step.terminated[0] == done
            assert done or np.array_equal(step.frames[0, 0], frame)
            terminal_steps += done
            if done:
                break
    assert game == "Pong" or terminal_steps > 0  # Breakout loses lives within 300 random steps
    assert len(record[0][0]) < 16 * 1024


def test_row_events_count_what_planning_injected_and_the_grid_diagnostics_split_them(memory_logger, monkeypatch):
    """The shares of injected rows that score or end an episode are the ones in the imagined buffer; the grid's
    quiet-rows diagnostic leaves none of them in, its events-only one nothing else."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent / "benchmarks"))
    planners = pytest.importorskip("diagnostic_planners")
    settings = dict(
        planning_model="emulator",
        learning_starts=300,
        model_learning_starts=300,
        planning_freq=100,
        n_rollouts=64,
        planning_horizon=10,
        buffer_size=5000,
        recent_buffer_size=2000,
        seed=0,
    )
    counts = {}
    for rows in ("all", "quiet", "events"):
        planner = {} if rows == "all" else {"planner_class": planners.RowFilterPlanner, "planner_kwargs": {"rows": rows}}
        model = DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1", seed=0), **settings, **planner)
        model.set_logger(memory_logger)
        model.learn(1000)
        store = model.replay_buffer.imagined_store
        assert 0 < len(store) < store.capacity  # nothing overwritten: the store holds every injected row
        rewards, dones = store.rewards[: len(store)], store.dones[: len(store)]
        fractions = model.diagnostics.row_event_fractions
        assert fractions["imagined_rewarded_fraction"] == pytest.approx((rewards != 0).mean())
        assert fractions["imagined_terminal_fraction"] == pytest.approx(dones.mean())
        counts[rows] = (int((rewards != 0).sum()), int(dones.sum()), len(store))
        # the real rows planning started from score about as often as random play in Breakout does
        assert 0.005 < fractions["recent_rewarded_fraction"] < 0.2 and fractions["recent_terminal_fraction"] > 0
    assert counts["all"][0] > 0 and counts["all"][1] > 0  # the full ceiling injects scoring and terminal rows
    assert counts["quiet"][:2] == (0, 0) and counts["quiet"][2] > 0
    scoring, ending, stored = counts["events"]
    assert scoring > 0 and ending > 0 and stored <= scoring + ending  # every row scores or ends (or both)


def test_row_events_count_unrounded_imagined_rewards_by_what_they_round_to(memory_logger):
    """With the paper's regression rewards (never exactly 0) a row scores when its reward rounds to -1 or 1: on
    MinAtar Breakout, where real rows score about 3% of the time, a fresh model's rows are not all "rewarded"."""
    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env("MinAtar/Breakout-v1", seed=0),
        use_validator=False,
        model_round_reward=False,
        learning_starts=200,
        model_learning_starts=200,
        model_train_freq=100,
        model_gradient_steps=5,
        planning_freq=100,
        n_rollouts=16,
        planning_horizon=3,
        buffer_size=2000,
        recent_buffer_size=500,
        seed=0,
    )
    model.set_logger(memory_logger)
    model.learn(600)
    rewards = model.replay_buffer.imagined_store.rewards[: len(model.replay_buffer.imagined_store)]
    assert len(rewards) > 0 and np.all(rewards != 0)  # the regression's rewards: "!= 0" would count every row
    fraction = model.diagnostics.row_event_fractions["imagined_rewarded_fraction"]
    assert fraction == pytest.approx((np.abs(rewards) >= 0.5).mean()) and fraction < 0.5


def test_the_replayed_real_events_control_copies_real_scoring_and_ending_rows(memory_logger, monkeypatch):
    """The events ceiling's control injects only rows the agent lived: each copied row equals a recent real one."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent / "benchmarks"))
    planners = pytest.importorskip("diagnostic_planners")
    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env("MinAtar/Breakout-v1", seed=0),
        planning_model="emulator",
        learning_starts=300,
        model_learning_starts=300,
        planning_freq=100,
        buffer_size=5000,
        recent_buffer_size=2000,
        seed=0,
        planner_class=planners.ReplayRealEventsPlanner,
        planner_kwargs={"per_round": 40},
    )
    model.set_logger(memory_logger)
    model.learn(1000)
    store, recent = model.replay_buffer.imagined_store, model.recent_buffer
    assert len(store) == 40 * 8  # rounds at 300, 400, ..., 1000
    rewards, dones = store.rewards[: len(store)], store.dones[: len(store)].astype(bool)
    assert ((rewards != 0) | dones).all() and (rewards != 0).any() and dones.any()
    real = {
        (o.tobytes(), int(a), float(r))
        for o, a, r in zip(recent.obs[recent.steps >= 0], recent.actions[recent.steps >= 0], recent.rewards[recent.steps >= 0], strict=True)
    }
    copied = zip(store.observations[: len(store)], store.actions[: len(store), 0], rewards, strict=True)
    assert all((o.tobytes(), int(a), float(r)) in real for o, a, r in copied)


def test_the_grid_row_filters_keep_the_rows_they_name(monkeypatch):
    """Three rollouts: one quiet, one that scores at its second step, one that ends at its first."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent / "benchmarks"))
    planners = pytest.importorskip("diagnostic_planners")
    from sb3_dyna.planner import ImaginedTransitions

    rollouts = np.array([0, 0, 0, 1, 1, 1, 2])
    rewards = np.array([0, 0, 0, 0, 1, 0, 0], dtype=np.float32)
    dones = np.array([0, 0, 0, 0, 0, 0, 1], dtype=bool)
    rows = np.arange(7)
    imagined = ImaginedTransitions(
        obs=rows,
        next_obs=rows + 1,
        actions=rows,
        rewards=rewards,
        dones=dones,
        rollouts=rollouts,
        rollout_lengths=np.array([3, 3, 1]),
        scores=np.ones(7),
        model_steps=7,
        horizon=3,
        first_actions=np.zeros(3, dtype=int),
    )

    kept = {}
    for kind in ("quiet", "events", "event_rollouts"):
        kept[kind] = planners.filter_rows(imagined, kind).obs.tolist()
    assert kept == {"quiet": [0, 1, 2, 3, 5], "events": [4, 6], "event_rollouts": [3, 4, 5, 6]}


def test_classic_control_has_an_emulator_whose_copies_step_as_the_environment_does():
    """A snapshot of CartPole restored and stepped gives the real next observation, reward and termination, and
    stepping the copy leaves the training environment alone; planning with it injects only rows of the real dynamics."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_dyna.emulator import ClassicControlEmulator

    env = make_vec_env("CartPole-v1", n_envs=1, seed=0)
    emulator = make_emulator(env)
    assert isinstance(emulator, ClassicControlEmulator)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(40):
        action = rng.integers(2, size=1)
        copy = emulator.restore(emulator.snapshot(0))
        predicted = emulator.step([copy], action)
        obs, reward, done, infos = env.step(action)
        real = infos[0]["terminal_observation"] if done[0] else obs[0]
        assert np.allclose(predicted.frames[0], real) and predicted.rewards[0] == reward[0]
        assert predicted.terminated[0] == (done[0] and not infos[0].get("TimeLimit.truncated", False))
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, planning_model="emulator", learning_starts=200, **{"planning_freq": 200})
    model.learn(1000)
    store = model.replay_buffer.imagined_store
    assert len(store) > 0
    # each injected row follows CartPole's own dynamics: step a fresh environment from the row's state
    from gymnasium.envs.classic_control import CartPoleEnv

    game = CartPoleEnv()
    for obs, action, next_obs in zip(store.observations[:50], store.actions[:50, 0], store.next_observations[:50], strict=True):
        game.reset()
        game.state = np.array(obs, dtype=np.float64)
        assert np.allclose(game.step(int(action))[0], next_obs, atol=1e-5)
