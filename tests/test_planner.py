import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from torch import nn

from sb3_dyna.env_model import EnvironmentModel, Prediction
from sb3_dyna.frames import FrameSpec
from sb3_dyna.planner import Planner

# Observations are two stacked frames [id, step]: the rollout id survives the batch compaction inside
# the planner, so a scripted validator can accept exactly L[id] steps of rollout `id`.
SPEC = FrameSpec(spaces.Box(-1e6, 1e6, (4,), np.float32), n_stack=2)


class CountingModel(nn.Module):
    """Next frame = [id, step + 1] of the newest frame; reward = 0.1 * action."""

    imagine_step = EnvironmentModel.imagine_step
    step, start = EnvironmentModel.step, EnvironmentModel.start  # the WorldModel interface the planner steps
    outcome = None  # reward and termination come from forward()
    round_reward = False
    termination_logit = 0.0  # a step is terminal at p > 0.5
    outcome_margin = None

    def __init__(self):
        super().__init__()
        self.spec = SPEC
        self.dummy = nn.Parameter(th.zeros(1))

    def forward(self, x, reward_history, actions):
        newest = x[:, 2:]
        return Prediction(th.stack([newest[:, 0], newest[:, 1] + 1], dim=1), 0.1 * actions.float(), None)


class ScriptedValidator(nn.Module):
    def __init__(self, accept_lengths):
        super().__init__()
        self.accept_lengths = th.as_tensor(accept_lengths)

    def probability(self, context, frame, actions):
        ids, steps = frame[:, 0].long(), frame[:, 1]
        return th.where(steps <= self.accept_lengths[ids], 0.9, 0.8)  # 0.8 is not > T = 0.8: rejected


class ConstantQ(nn.Module):
    def forward(self, obs):
        return th.tensor([[0.0, 1.0, 0.0]]).repeat(len(obs), 1)  # greedy action: 1


def start_states(m):
    ids = np.arange(m, dtype=np.float32)
    obs = np.stack([ids, np.zeros(m), ids, np.zeros(m)], axis=1).astype(np.float32)
    return obs, np.zeros((m, 1), np.float32), np.zeros(m, np.int64)


def make_planner(validator, horizon=6, sticky=0.0):
    return Planner(SPEC, CountingModel(), validator, ConstantQ(), 3, horizon, threshold=0.8, sticky_action_prob=sticky)


def test_rollouts_stop_at_first_rejected_frame():
    lengths = [0, 1, 3, 6, 2, 6, 5, 0]
    planner = make_planner(ScriptedValidator(lengths))
    imagined = planner.rollout(*start_states(len(lengths)), exploration_rate=0.0, rng=np.random.default_rng(0))
    assert imagined.rollout_lengths.tolist() == lengths
    assert len(imagined.actions) == sum(lengths)
    # exactly the accepted prefix of each rollout: steps 1..L[id]
    got = sorted(zip(imagined.next_obs[:, 2].astype(int), imagined.next_obs[:, 3].astype(int), strict=True))
    assert got == sorted((i, s) for i, n in enumerate(lengths) for s in range(1, n + 1))
    # rejected rollouts stop: only still-running rollouts cost a model step
    assert imagined.model_steps == sum(min(n + 1, 6) for n in lengths)


def test_next_stack_is_shifted_stack_plus_prediction():
    imagined = make_planner(ScriptedValidator([6] * 4)).rollout(*start_states(4), 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(imagined.next_obs[:, :2], imagined.obs[:, 2:])
    np.testing.assert_array_equal(imagined.next_obs[:, 2:], imagined.obs[:, 2:] + np.array([0, 1]))
    np.testing.assert_allclose(imagined.rewards, 0.1 * imagined.actions)


def test_without_validator_every_rollout_runs_k_steps():
    imagined = make_planner(None, horizon=7).rollout(*start_states(10), 0.0, np.random.default_rng(0))
    assert len(imagined.actions) == 10 * 7 and imagined.model_steps == 70
    assert (imagined.rollout_lengths == 7).all()


def test_sticky_actions_repeat_at_configured_rate():
    m = 4000
    imagined = make_planner(None, horizon=1, sticky=0.25).rollout(*start_states(m), 0.0, np.random.default_rng(1))
    repeated = (imagined.actions == 0).mean()  # previous action 0, greedy action 1
    assert repeated == pytest.approx(0.25, abs=0.025)


def test_exploration_rate_drives_random_actions():
    imagined = make_planner(None, horizon=1).rollout(*start_states(3000), 1.0, np.random.default_rng(2))
    assert np.bincount(imagined.actions, minlength=3) / 3000 == pytest.approx([1 / 3] * 3, abs=0.04)


class TerminatingModel(CountingModel):
    """CountingModel whose step ``ends[id]`` ends the episode (termination logit > 0 there)."""

    def __init__(self, ends):
        super().__init__()
        self.ends = th.as_tensor(ends)

    def forward(self, x, reward_history, actions):
        frame, reward, _ = super().forward(x, reward_history, actions)
        return Prediction(frame, reward, th.where(frame[:, 1] == self.ends[frame[:, 0].long()], 5.0, -5.0))


def test_a_predicted_termination_ends_the_rollout_with_done():
    ends = [1, 3, 9, 2]  # 9 > K: that rollout never ends early
    planner = Planner(SPEC, TerminatingModel(ends), None, ConstantQ(), 3, 6, threshold=0.8, sticky_action_prob=0.0)
    imagined = planner.rollout(*start_states(4), exploration_rate=0.0, rng=np.random.default_rng(0))
    assert imagined.rollout_lengths.tolist() == [1, 3, 6, 2]
    ids, steps = imagined.next_obs[:, 2].astype(int), imagined.next_obs[:, 3].astype(int)
    # done exactly on the step the model predicts terminal, nowhere else
    np.testing.assert_array_equal(imagined.dones, steps == np.asarray(ends)[ids])
    assert imagined.dones.sum() == 3


class UnsureModel(CountingModel):
    """CountingModel (reward 0.1, termination p = 0.007) that is unsure of step ``doubtful_end[id]``'s termination
    (p = 0.52) and of step ``doubtful_reward[id]``'s reward (0.5), with an outcome margin of 0.2."""

    outcome_margin = 0.2

    def __init__(self, doubtful_end, doubtful_reward):
        super().__init__()
        self.doubtful_end, self.doubtful_reward = th.as_tensor(doubtful_end), th.as_tensor(doubtful_reward)

    def forward(self, x, reward_history, actions):
        frame, reward, _ = super().forward(x, reward_history, actions)
        ids, steps = frame[:, 0].long(), frame[:, 1]
        reward = th.where(steps == self.doubtful_reward[ids], 0.5, reward)
        return Prediction(frame, reward, th.where(steps == self.doubtful_end[ids], 0.1, -5.0))  # p = 0.52: terminal, if accepted


def test_a_rollout_stops_before_the_first_step_whose_outcome_the_model_is_unsure_of():
    doubtful_end, doubtful_reward = [1, 4, 9, 9, 3], [9, 9, 2, 9, 5]  # 9 > K: never
    planner = Planner(SPEC, UnsureModel(doubtful_end, doubtful_reward), None, ConstantQ(), 3, 6, threshold=0.8, sticky_action_prob=0.0)
    imagined = planner.rollout(*start_states(5), exploration_rate=0.0, rng=np.random.default_rng(0))
    assert imagined.rollout_lengths.tolist() == [0, 3, 1, 6, 2]
    assert imagined.unsure_steps == 4 and imagined.model_steps == 16  # the four stops, each one step past the accepted
    np.testing.assert_allclose(imagined.rewards, 0.1)  # no doubtful reward reached the buffer
    assert not imagined.dones.any()


def test_random_first_action_is_a_counterfactual_and_later_actions_follow_the_policy():
    planner = Planner(SPEC, CountingModel(), None, ConstantQ(), 3, 4, threshold=0.8, sticky_action_prob=1.0, random_first_action=True)
    m = 600
    imagined = planner.rollout(*start_states(m), exploration_rate=0.0, rng=np.random.default_rng(0))
    steps = imagined.next_obs[:, 3].astype(int)
    first, later = imagined.actions[steps == 1], imagined.actions[steps > 1]
    # the first action is uniform over the 3 actions (neither the greedy 1 nor the sticky previous 0) ...
    counts = np.bincount(first, minlength=3)
    assert len(first) == m and (np.abs(counts / m - 1 / 3) < 0.06).all(), counts
    # ... and with sticky probability 1 every later action repeats it
    assert (imagined.rollouts[steps == 1] == np.arange(m)).all()
    np.testing.assert_array_equal(later, first[imagined.rollouts[steps > 1]])


def test_planning_epsilon_has_a_floor(memory_logger):
    from sb3_dyna import DynaDQN
    from tests.conftest import FAST_DYNA
    from tests.test_run import logged_columns

    model = DynaDQN(
        "MlpPolicy",
        "CartPole-v1",
        seed=0,
        planning_exploration_floor=0.4,
        exploration_strategy="linear",
        exploration_initial_eps=0.05,
        exploration_final_eps=0.05,
        **FAST_DYNA,
    )
    model.set_logger(memory_logger)
    rates = []
    rollout = model.planner.rollout
    model.planner.rollout = lambda *args, **kwargs: rates.append(args[3]) or rollout(*args, **kwargs)
    model.learn(300, log_interval=1)
    assert rates and all(rate == 0.4 for rate in rates)  # max(live 0.05, floor 0.4)
    assert "dyna/planning_exploration_rate" in logged_columns(memory_logger)[0]


@pytest.mark.parametrize("counterfactual", [False, True])
def test_first_action_repeats_count_rollouts_that_begin_as_the_agent_did(counterfactual):
    from sb3_dyna import DynaDQN
    from tests.conftest import FAST_DYNA

    # greedy acting on a Q-network that never trains (no gradient steps), greedy planning without sticky
    # actions: every rollout begins with the action the agent took from its start state, unless it is a counterfactual
    settings = {
        **FAST_DYNA,
        "learning_starts": 0,
        "gradient_steps": 0,
        "exploration_strategy": "linear",
        "exploration_initial_eps": 0.0,
        "exploration_final_eps": 0.0,
        "sticky_action_prob": 0.0,
        "n_rollouts": 64,
        "planning_random_first_action": counterfactual,
    }
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **settings)
    assert np.isnan(model.diagnostics.first_action_repeat_fraction)
    model.learn(400)
    rollouts = model.diagnostics.first_action_totals["rollouts"]
    assert rollouts == 64 * 7  # planning at steps 100, 150, ..., 400
    if counterfactual:
        assert abs(model.diagnostics.first_action_repeat_fraction - 0.5) < 0.08  # uniform over CartPole's 2 actions
    else:
        assert model.diagnostics.first_action_repeat_fraction == 1.0
