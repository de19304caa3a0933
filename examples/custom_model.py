"""
Plug in a world model and an acceptance rule of your own (docs/extending.md walks through this file).

The model is an ensemble of the paper's environment models (PETS, MBPO): each member is trained on the same real
windows from its own initialisation; a rollout follows the members' majority frame, and the rule accepts a step while
the members agree on it. No validator is trained (``use_validator=False``): the ensemble judges itself.

    python examples/custom_model.py                  # MinAtar Breakout, about a CPU minute; prints one JSON line
    python examples/custom_model.py --timesteps 20000 --members 5
"""

import argparse
import json

import torch as th

from sb3_dyna import DynaDQN, make_minatar_env
from sb3_dyna.buffers import Windows
from sb3_dyna.env_model import EnvironmentModel
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import AcceptanceRule, JudgedStep, ModelLoss, ModelState, SimulatedStep, WorldModel


class EnsembleModel(WorldModel):
    """
    ``members`` environment models; the imagined frame is the members' per-cell majority (binary frames), and each
    step tells the rule how many cells the members disagree on (``extras["disagreement"]``).

    :param spec: the frame layout (given by DynaDQN)
    :param n_actions: the number of actions (given by DynaDQN)
    :param members: ensemble size
    :param member_kwargs: keyword arguments of each ``EnvironmentModel`` member
    """

    def __init__(self, spec: FrameSpec, n_actions: int, members: int = 3, **member_kwargs) -> None:
        super().__init__(spec, n_actions)
        if spec.kind != "binary":
            raise ValueError(f"EnsembleModel votes on binary frames (MinAtar); got {spec.kind} observations")
        self.members = th.nn.ModuleList(EnvironmentModel(spec, n_actions, **member_kwargs) for _ in range(members))

    def loss(self, windows: Windows) -> ModelLoss:
        parts = [member.loss(windows) for member in self.members]
        mean = [sum(getattr(p, name) for p in parts) / len(parts) for name in ("loss", "frame", "reward", "termination")]
        return ModelLoss(*mean, first_frame=None)  # the trainer asks step() for the validator's fakes, if it has one

    def step(self, state: ModelState, actions: th.Tensor) -> SimulatedStep:
        steps = [member.step(state, actions) for member in self.members]
        frames = th.stack([s.frame for s in steps]).float()  # (members, B, C, H, W) of 0 / 1
        votes = frames.mean(0)
        frame = (votes > 0.5).to(steps[0].frame.dtype)
        disagreement = ((votes > 0) & (votes < 1)).flatten(1).sum(1)  # cells not all members drew alike
        reward = th.stack([s.reward for s in steps]).median(0).values
        terminated = th.stack([s.terminated for s in steps]).float().mean(0) > 0.5
        sure = th.stack([s.sure for s in steps]).all(0)
        next_state = ModelState(self.spec.shift(state.obs, frame), th.zeros_like(state.memory))
        if state.memory.shape[1]:  # the reward history of the next stack
            next_state = ModelState(next_state.obs, th.cat([state.memory[:, 1:], reward.unsqueeze(1)], dim=1))
        return SimulatedStep(frame, reward, terminated, sure, next_state, extras={"disagreement": disagreement})


class AgreementAcceptance(AcceptanceRule):
    """
    Accept a step while the ensemble's members disagree on at most ``max_cells`` cells of its frame.

    :param max_cells: how many disputed cells a step may have
    """

    def __init__(self, max_cells: int = 0) -> None:
        self.max_cells = max_cells

    def accept(self, judged: JudgedStep) -> th.Tensor:
        assert judged.step.extras is not None, "AgreementAcceptance needs a model that reports its disagreement"
        return (judged.step.extras["disagreement"] <= self.max_cells) & judged.step.sure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=6000)
    parser.add_argument("--members", type=int, default=3)
    parser.add_argument("--max-cells", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env_id = "MinAtar/Breakout-v1"
    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env(env_id, seed=args.seed),
        learning_starts=1000,
        planning_freq=500,
        n_rollouts=100,
        planning_horizon=5,
        use_validator=False,  # the ensemble judges itself
        ground_truth_metrics=True,  # and the emulator, stepping beside it, says how often it was right
        model_class=EnsembleModel,
        model_kwargs={"members": args.members},
        model_training_kwargs={
            "learning_starts": 1000,
            "train_freq": 250,
            "learning_rate": 2e-4,  # the default's first stage
            "batch_size": 32,
            "curriculum": (1,),  # one-step training throughout
            "curriculum_switch": (),
        },
        acceptance_class=AgreementAcceptance,
        acceptance_kwargs={"max_cells": args.max_cells},
        seed=args.seed,
    )
    model.learn(args.timesteps)
    attempted = accepted = 0
    imagined = model.plan()  # one more planning round, read out: how many of its steps the rule kept
    if imagined is not None:
        attempted, accepted = imagined.model_steps, len(imagined.actions)
    print(
        json.dumps(
            {
                "env": env_id,
                "timesteps": args.timesteps,
                "members": args.members,
                "max_cells": args.max_cells,
                "model_updates": model.n_model_updates,
                "imagined_transitions_injected": model.n_imagined,
                "last_round": {"attempted_steps": attempted, "accepted_steps": accepted},
                # of the injected rows, the share whose frame chain equals the emulator's
                "injected_exact_fraction": round(model.diagnostics.validator_truth_totals["injected_exact_fraction"], 3),
            }
        )
    )


if __name__ == "__main__":
    main()
