"""
What planning steps (``sb3_dyna.interfaces.Simulator``): the learned world model, or the real environment
restored to each start state (the perfect-model ceiling, and the ground truth beside the learned model).
"""

from typing import Any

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
        if getattr(self.model, "context_frames", None) is None:  # a model without memory: the two-argument start
            return self.model.start(obs, reward_history)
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
        memory = state.memory  # the reward history; beside a model with memory of its own (ground truth) only the
        # step's frame and outcome are read, and the model's memory passes through untouched
        if isinstance(memory, th.Tensor):
            memory = shift_reward_history(memory, reward.clamp(-1.0, 1.0))
        next_state = ModelState(self.spec.shift(state.obs, frame), memory)
        return SimulatedStep(frame, reward, terminated, th.ones_like(terminated, dtype=th.bool), next_state)

    def keep(self, rows: th.Tensor) -> None:
        kept = rows.cpu().numpy()
        self.games = [self.games[i] for i in np.asarray(kept).reshape(-1).tolist()]


class ValidityJudge(EmulatorSimulator):
    """
    Ground truth that fits randomness: an imagined step (frame, reward, termination) is *valid* when the emulator can
    produce it, i.e. equals one of ``draws`` outcomes of the game restored to the rollout's state with fresh random
    numbers and stepped with the same action (the first draw is the game's own future, the one exactness compares
    with). After a valid step the game goes on from the draw that matched, so the next step is judged from a state
    consistent with the imagined path. Draws stop at the first match: the verdict is the same as after all of them.

    Where the game draws nothing but sticky actions the support is two outcomes at most. Where one step has more
    outcomes than draws can cover (Freeway's rewarded step redraws all eight cars: 10^8 frames), the emulator may
    know the support without drawing (``Emulator.alike``; ``MinAtarEmulator`` knows Freeway's): a draw that is
    another outcome of the same kind is checked against it. Elsewhere ``draws`` can miss rare outcomes: ``unseen``
    counts, per judged step, the draws whose outcome no other draw of that step gave (Good-Turing: ``unseen /
    (draws x steps)`` estimates the missed probability mass), computed on the steps that needed every draw.

    :param emulator: restores, redraws and steps the games
    :param spec: the frame layout
    :param draws: outcomes drawn per judged step, N >= 1 (N = 1: the game's own future alone, exactness)
    :param seed: of the draws' random numbers, apart from every generator of the agent
    """

    def __init__(self, emulator: Emulator, spec: FrameSpec, draws: int, seed: int = 0) -> None:
        super().__init__(emulator, spec)
        self.draws = draws
        # an emulator that cannot redraw its random numbers (ALE's console, classic control, which draws none after
        # the reset) is judged by its own future alone: validity is exactness there
        self.redraws = type(emulator).redraw is not Emulator.redraw and type(emulator).capture is not Emulator.capture
        self.rng = np.random.default_rng(seed)
        self.exhausted = self.unseen = 0  # steps that needed all draws, and their outcomes seen once

    def frame_matches(self, predicted: np.ndarray, drawn: np.ndarray) -> bool:
        """One predicted frame against one drawn frame, as ``FrameSpec.frames_match`` has it (exact, or within the
        tolerance). Binary frames are compared as arrays: a judged step may take 64 draws, and a tensor compare
        costs about ten times an array one on a 10 x 10 frame."""
        if self.spec.kind == "binary":
            return np.array_equal(predicted, drawn)
        return bool(self.spec.frames_match(th.as_tensor(predicted[None]), th.as_tensor(drawn[None]))[0])

    def judge(self, actions: th.Tensor, step: SimulatedStep, on_track: th.Tensor | None = None) -> tuple[th.Tensor, SimulatedStep]:
        """
        :param on_track: which rollouts are still valid so far (None: all); the others are not judged again (a
            rollout is correct only while every step of it is valid), which bounds the draws spent on invalid steps
            to one step per rollout
        :return: per rollout, whether ``step`` is valid, and the emulator's step to compare it with (the matching
            draw where valid, the game's own future otherwise; the model's own step where not judged); the games
            advance along it
        """
        device = step.frame.device
        acts = actions.cpu().numpy()
        frames = step.frame.cpu().numpy()  # one transfer
        rewards = np.round(step.reward.clamp(-1.0, 1.0).cpu().numpy())  # a reward is valid when it rounds to the true one
        terminated = step.terminated.cpu().numpy()
        valid = np.zeros(len(self.games), dtype=bool)
        true = [frames.copy(), rewards.astype(np.float32), terminated.copy()]
        judged = np.ones(len(self.games), bool) if on_track is None else on_track.cpu().numpy()

        def settle(out, game: Any, i: int) -> tuple[bool, bool, Any]:
            """Whether this draw shows the prediction, whether the emulator knows the draw's outcomes (then no
            further draw can show it where this one does not), and the game that shows it (the draw itself, or its
            ``Emulator.alike`` outcome)."""
            if np.clip(out.rewards[0], -1, 1) != rewards[i] or bool(out.terminated[0] != terminated[i]):
                return False, False, game
            if self.frame_matches(frames[i], out.frames[0]):
                return True, False, game
            known, alike = self.emulator.alike(game, float(out.rewards[0]), frames[i])
            if alike is None:
                return False, known, game
            out.frames[0] = frames[i]  # the outcome's frame, equal to the prediction by value (Emulator.alike)
            return True, known, alike

        for i in np.flatnonzero(judged).tolist():
            game = self.games[i]
            before = self.emulator.capture(game) if self.redraws else b""
            out = self.emulator.step([game], acts[i : i + 1])  # the game's own future
            seen = {(out.frames[0].tobytes(), float(out.rewards[0]), bool(out.terminated[0])): 1}
            (match, known, self.games[i]), draw = settle(out, game, i), 1
            while not (match or known) and self.redraws and draw < self.draws:
                other = self.emulator.redraw(before, int(self.rng.integers(2**31)))
                drawn = self.emulator.step([other], acts[i : i + 1])
                key = (drawn.frames[0].tobytes(), float(drawn.rewards[0]), bool(drawn.terminated[0]))
                seen[key] = seen.get(key, 0) + 1
                draw += 1
                match, known, settled = settle(drawn, other, i)
                if match:
                    out, self.games[i] = drawn, settled
            if not (match or known):  # the draws ran out: a miss that more draws might have found
                self.exhausted += 1
                self.unseen += sum(count == 1 for count in seen.values())
            valid[i] = match
            true[0][i], true[1][i], true[2][i] = out.frames[0], out.rewards[0], out.terminated[0]
        real = SimulatedStep(
            th.as_tensor(true[0], device=device),
            th.as_tensor(true[1], device=device),
            th.as_tensor(true[2], device=device),
            th.ones(len(valid), dtype=th.bool, device=device),
            step.next_state,
        )
        return th.as_tensor(valid, device=device), real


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
