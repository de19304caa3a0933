"""
What planning steps (``sb3_dyna.interfaces.Simulator``): the learned world model, or the real environment
restored to each start state (the perfect-model ceiling, and the ground truth beside the learned model).
"""

import numpy as np
import torch as th

from sb3_dyna.buffers import Windows
from sb3_dyna.emulator import Emulator
from sb3_dyna.env_model import shift_reward_history
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import ModelState, SimulatedStep, Simulator, WorldModel


class LearnedSimulator(Simulator):
    """Imagined steps of a ``WorldModel``: one batched forward pass per step; the state carries everything."""

    def __init__(self, model: WorldModel) -> None:
        self.model = model

    def start(self, obs: th.Tensor, reward_history: th.Tensor, snapshots: list[bytes] | None, context: Windows | None = None) -> ModelState:
        return self.model.start(obs, reward_history, context)

    def step(self, state: ModelState, actions: th.Tensor) -> SimulatedStep:
        return self.model.step(state, actions)


class EmulatorSimulator(Simulator):
    """
    The real environment's steps from restored snapshots: its own frames, clipped rewards and terminations, and
    always sure of them. The games live on the host, one per rollout; ``keep`` drops those that stopped.

    :param emulator: restores and steps the games
    :param spec: the frame layout of the observations
    """

    def __init__(self, emulator: Emulator, spec: FrameSpec) -> None:
        self.emulator, self.spec = emulator, spec
        self.games: list = []

    def start(self, obs: th.Tensor, reward_history: th.Tensor, snapshots: list[bytes] | None, context: Windows | None = None) -> ModelState:
        if snapshots is None:
            raise ValueError("planning with an emulator needs the snapshots of the start states")
        self.games = [self.emulator.restore(snapshot) for snapshot in snapshots]
        return ModelState(obs, reward_history)

    def step(self, state: ModelState, actions: th.Tensor) -> SimulatedStep:
        device = state.obs.device
        real = self.emulator.step(self.games, actions.cpu().numpy())
        frame = th.as_tensor(real.frames, device=device).to(state.obs.dtype)
        reward = th.as_tensor(real.rewards, device=device)
        terminated = th.as_tensor(real.terminated, device=device)
        assert isinstance(state.memory, th.Tensor)  # the emulator's rollouts carry the reward history alone
        next_state = ModelState(self.spec.shift(state.obs, frame), shift_reward_history(state.memory, reward.clamp(-1.0, 1.0)))
        return SimulatedStep(frame, reward, terminated, th.ones_like(terminated, dtype=th.bool), next_state)

    def keep(self, rows: th.Tensor) -> None:
        kept = rows.cpu().numpy()
        self.games = [self.games[i] for i in np.asarray(kept).reshape(-1).tolist()]


def roll_along(model: WorldModel, state: ModelState, actions: th.Tensor) -> list[SimulatedStep]:
    """
    The open-loop rollout: ``model`` stepped along given actions ``(B, K)`` from ``state``, every step kept, none
    stopped. Planning's closed loop (actions from the Q-network, stopped by the acceptance rule) is
    ``Planner.rollout``; this one serves the checks against real windows: the validator's rollout pairs
    (``DynamicsTrainer.rollout_pairs``), the K-step errors of ``benchmarks/model_quality.py``, the throughput bench.
    """
    steps = []
    for k in range(actions.shape[1]):
        step = model.step(state, actions[:, k])
        steps.append(step)
        state = step.next_state
    return steps
