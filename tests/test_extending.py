"""A user's own world model, validator and acceptance rule plug in by class; vector observations plan at the defaults."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_dyna import DynaDQN
from sb3_dyna.env_model import EnvironmentModel
from sb3_dyna.interfaces import AcceptanceRule, FrameValidator, JudgedStep, ModelState, SimulatedStep
from sb3_dyna.validator import Validator
from tests.conftest import FAST_DYNA

CALLS: dict[str, int] = {}


class CountingModel(EnvironmentModel):
    """The default model, counting what DynaDQN asks of it through the WorldModel interface."""

    def __init__(self, spec, n_actions, tag: str = "", **kwargs) -> None:
        super().__init__(spec, n_actions, **kwargs)
        self.tag = tag

    def step(self, state: ModelState, actions: th.Tensor) -> SimulatedStep:
        CALLS["step"] = CALLS.get("step", 0) + 1
        return super().step(state, actions)

    def loss(self, windows):
        CALLS["loss"] = CALLS.get("loss", 0) + 1
        return super().loss(windows)


class LinearValidator(FrameValidator):
    """The smallest validator: one linear layer of context, frame and action."""

    def __init__(self, spec, n_actions, arch, scale: float = 1.0) -> None:
        super().__init__()
        self.spec, self.n_actions, self.scale = spec, n_actions, scale
        inputs = (spec.n_context + 1) * spec.float_frame_size + n_actions
        self.linear = th.nn.Linear(inputs, 1)

    def forward(self, context, frame, actions):
        CALLS["validator"] = CALLS.get("validator", 0) + 1
        x = th.cat(
            [
                self.spec.to_float(context).flatten(1),
                self.spec.to_float(frame).flatten(1),
                th.nn.functional.one_hot(actions.long(), self.n_actions).float(),
            ],
            dim=1,
        )
        return self.scale * self.linear(x).squeeze(1)


class FirstSteps(AcceptanceRule):
    """Accepts the first ``depth`` steps of every rollout and nothing after: a rule whose effect is easy to see."""

    def __init__(self, depth: int = 1) -> None:
        self.depth = depth

    def accept(self, judged: JudgedStep) -> th.Tensor:
        return th.full_like(judged.step.sure, judged.depth < self.depth)


def test_a_user_model_validator_and_rule_plug_in_by_class():
    CALLS.clear()
    model = DynaDQN(
        "MlpPolicy",
        "CartPole-v1",
        seed=0,
        **{**FAST_DYNA, "validator_acceptance": "threshold"},
        model_class=CountingModel,
        model_kwargs={"tag": "mine", "arch": "mlp", "predict_termination": False},
        validator_class=LinearValidator,
        validator_kwargs={"scale": 2.0},
        acceptance_class=FirstSteps,
        acceptance_kwargs={"depth": 2},
    )
    assert isinstance(model.env_model, CountingModel) and model.env_model.tag == "mine"
    assert isinstance(model.validator, LinearValidator) and model.validator.scale == 2.0
    assert isinstance(model.planner.acceptance, FirstSteps)
    model.learn(400)
    assert CALLS["loss"] > 0 and CALLS["step"] > 0 and CALLS["validator"] > 0
    # the rule decided: every rollout kept exactly its first two steps (this model predicts no terminations)
    imagined = model.plan()
    assert imagined is not None and (imagined.rollout_lengths == 2).all()
    assert len(imagined.actions) == 2 * FAST_DYNA["n_rollouts"]


def test_a_user_model_class_gets_its_model_kwargs_unchecked_by_the_default_declarations():
    # ModelSettings has no "tag": the default model's declarations do not apply to a class of the user's own
    model = DynaDQN("MlpPolicy", "CartPole-v1", model_class=CountingModel, model_kwargs={"tag": "x"}, **FAST_DYNA)
    assert model.settings.model is None and model.env_model.tag == "x"
    with pytest.raises(ValueError, match=r"model_kwargs: unknown key\(s\) \['tag'\]"):
        DynaDQN("MlpPolicy", "CartPole-v1", model_kwargs={"tag": "x"})


def test_a_bad_acceptance_class_is_named():
    with pytest.raises(ValueError, match=r"acceptance_class=.*must be a subclass of sb3_dyna.interfaces.AcceptanceRule"):
        DynaDQN("MlpPolicy", "CartPole-v1", acceptance_class=Validator)


def cartpole_truth(obs: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CartPole's own physics from each stored state: the ground truth of an imagined next state and termination."""
    sim = gym.make("CartPole-v1").unwrapped
    sim.reset(seed=0)
    states, terminated = [], []
    for state, action in zip(obs, actions, strict=True):
        sim.state = np.asarray(state, dtype=np.float64)
        sim.steps_beyond_terminated = None
        next_state, _, ends, _, _ = sim.step(int(action))
        states.append(next_state)
        terminated.append(ends)
    return np.asarray(states), np.asarray(terminated)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1"])
def test_vector_observations_plan_at_the_defaults(env_id):
    """
    At the class defaults, planning on vector observations injects imagined transitions (a continuous prediction
    counts as real within FrameSpec's tolerance, and the threshold is calibrated). On CartPole, whose physics we can
    replay from any state, the injected next states are far closer to the truth than copying the state is.
    """
    model = DynaDQN("MlpPolicy", env_id, seed=0)
    model.learn(5000)
    assert model.calibrated_acceptance and model.n_imagined > 100
    if env_id == "CartPole-v1":
        stored = model.replay_buffer.stored_imagined()  # every injected row (the first rounds' model is the weakest)
        truth, terminated = cartpole_truth(stored.obs, stored.actions[:, 0])
        model_error = np.abs(stored.next_obs - truth).max(axis=1)
        copy_error = np.abs(stored.obs - truth).max(axis=1)
        # measured at seed 0: 0.031 against 0.311 over 3,927 rows
        assert np.median(model_error) < 0.2 * np.median(copy_error), (np.median(model_error), np.median(copy_error))
        # the outcome is read from the two states (outcome_defaults): imagined rows end where the physics ends them.
        # A model without a termination head catches none of the ends (and half of its rows at 20k steps ran past
        # one); measured at seed 0: 64 of 124, with 302 false alarms (the 10x weight errs towards ending)
        done = stored.dones.reshape(-1).astype(bool)
        assert terminated.sum() > 20 and (done & terminated).sum() > terminated.sum() / 3, (
            (done & terminated).sum(),
            done.sum(),
            terminated.sum(),
        )
