"""
Where a trained sampling model's rewards go wrong, on its own agent's play: the outcome heads given the *real* next
frame (teacher-forced, as they are trained), and the model's drawn steps from the same states.

A saved DynaDQN with ``model_class="sampled"`` plays ``--steps`` real steps of its game (greedy, ``--epsilon``
random actions); on every transition:

- ``heads``: the outcome heads read (newest real frame, real next frame, action, step) and decide, with and
  without the loss weights undone (``OutcomeMixture.decide``): rewards called against the real ones, episode
  ends called against the real ones, and rewards called at real episode ends (an enemy taken for a gold);
- ``drawn``: one step drawn from the model at the same state (frame, reward, termination): the share of frames
  exact, at the real rewarded steps too, and where its rewarded and terminal draws fall (as the model draws them;
  with ``--one-cell``, every cell by its mode); ``drawn_one_cell`` (``--one-cell``): the same draws with
  ``model_kwargs`` ``one_cell``, its channels the model's own if it was trained with the setting, else those with
  one cell in every real next frame of this play;
- ``heads_fresh`` (``--fresh-heads N``): heads of the same architecture, re-initialised and trained N updates
  (``--batch-size``, Adam at 1e-3, the model's loss weights) on another ``--train-steps`` of the agent's play
  (``--train-epsilon``), judged on the same play as the model's own: whether the agent's data can teach what the
  online heads did not learn;
- ``heads_tuned`` (``--tune-heads N``): the model's own heads trained N updates more on that play, as they are:
  whether they can unlearn it.

    python benchmarks/outcome_heads.py --model benchmarks/results/strong_minatar/models/Asterix__dyna_sampled__s1.zip
Writes benchmarks/results/outcome_heads/{model file's stem}[_{--tag}].json (or into --out).
"""

import argparse
import copy
import json
from pathlib import Path

import numpy as np
import torch as th
from machine import provenance

from sb3_dyna import DynaDQN, make_minatar_env
from sb3_dyna.binary_frame_dynamics import SampledDynamics
from sb3_dyna.outcome_mixture import OutcomeMixture
from sb3_dyna.sampled_model import SampledWorldModel
from sb3_dyna.trainer import reinitialise
from sb3_dyna.visualize import EpisodeContext

RESULTS = Path(__file__).resolve().parent / "results" / "outcome_heads"


def play(model: DynaDQN, env_id: str, steps: int, epsilon: float, seed: int) -> dict[str, th.Tensor]:
    """
    ``steps`` transitions of the model's agent, each with the context the model reads (as the recent buffer gives
    it: the first frame repeated, previous action 0 and step 0 after a reset), on the CPU.

    :param model: a DynaDQN whose model has memory (``SampledWorldModel``)
    :param env_id: its MinAtar game
    :param epsilon: the share of uniformly random actions
    :param seed: the environment's and the random actions' seed
    :return: ``frames`` (the model's input frames, oldest first), ``previous_actions``, ``actions``, ``episode_steps``,
        ``next_frames`` (the terminal observation at an episode's end), ``rewards`` (clipped) and ``terminated``
        (ends that are not time limits)
    """
    env = DynaDQN._wrap_env(make_minatar_env(env_id, seed=seed), verbose=0, monitor_wrapper=False)
    context = EpisodeContext(model.frame_spec, model.env_model.context_frames)  # type: ignore[union-attr]
    obs = np.asarray(env.reset())
    context.reset(obs)
    rng, rows = np.random.default_rng(seed), []
    for _ in range(steps):
        greedy = rng.random() >= epsilon
        action = model.predict(obs, deterministic=True)[0] if greedy else np.array([rng.integers(model.action_space.n)])  # type: ignore[attr-defined]
        window = context.windows(th.device("cpu"))
        next_obs, reward, dones, infos = env.step(action)
        truncated = bool(dones[0]) and infos[0].get("TimeLimit.truncated", False)
        true_next = infos[0]["terminal_observation"] if dones[0] else next_obs[0]
        assert window.history is not None and window.episode_steps is not None
        rows.append(
            (
                th.cat([window.history, window.obs[:, None]], 1)[0],
                window.previous_actions[0],
                int(action[0]),
                window.episode_steps[0],
                th.as_tensor(np.asarray(true_next)),
                float(np.clip(reward[0], -1, 1)),
                bool(dones[0]) and not truncated,
            )
        )
        context.step(int(action[0]), np.asarray(next_obs), bool(dones[0]))
        obs = np.asarray(next_obs)
    names = ("frames", "previous_actions", "actions", "episode_steps", "next_frames", "rewards", "terminated")
    return {name: th.stack([th.as_tensor(row[i]) for row in rows]) for i, name in enumerate(names)}


def train_heads(
    dynamics: OutcomeMixture, data: dict[str, th.Tensor], updates: int, seed: int, reset: bool, batch_size: int = 64
) -> OutcomeMixture:
    """
    A copy of ``dynamics`` whose outcome heads alone are trained on ``data`` (``head_loss``, Adam at 1e-3).

    :param data: ``play``'s transitions (moved to the heads' device batch by batch)
    :param updates: gradient steps
    :param seed: seeds the re-initialisation and the batches (torch's global generator is left as it was)
    :param reset: re-initialise the heads first (fresh heads), or go on from the trained ones
    """
    trained = copy.deepcopy(dynamics)
    device = next(trained.parameters()).device
    modules = trained.head_modules()
    with th.random.fork_rng(devices=[]):
        th.manual_seed(seed)
        if reset:
            reinitialise(modules)
    optimizer = th.optim.Adam([p for module in modules for p in module.parameters()], lr=1e-3)
    generator = th.Generator().manual_seed(seed)
    names = ("next_frames", "actions", "episode_steps", "rewards", "terminated")
    for _ in range(updates):
        rows = th.randint(len(data["rewards"]), (batch_size,), generator=generator)
        reward_loss, termination_loss = trained.head_loss(data["frames"][rows, -1].to(device), *(data[k][rows].to(device) for k in names))
        optimizer.zero_grad()
        (reward_loss + termination_loss).backward()
        optimizer.step()
    return trained


def play_arguments(description: str | None, results: Path) -> argparse.ArgumentParser:
    """A parser with the options of a probe on a saved model's own play (``--model``, ``--env``, ``--steps``,
    ``--epsilon``, ``--seed``, and ``--out``, by default ``results``)."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(results))
    parser.add_argument("--model", required=True, help="a DynaDQN zip with model_class=sampled, on MinAtar")
    parser.add_argument("--env", default=None, help="default: MinAtar/<the zip's game>-v1 (the grid's names, Game__method__sS.zip)")
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--epsilon", type=float, default=0.05)
    parser.add_argument("--seed", type=int, default=11)
    return parser


def load_sampling_model(args: argparse.Namespace, parser: argparse.ArgumentParser) -> tuple[DynaDQN, str]:
    """The ``--model`` zip on the CPU (one thread), refused unless its model is a ``SampledWorldModel``, and its game."""
    th.set_num_threads(1)
    model = DynaDQN.load(args.model, device="cpu")
    if not isinstance(model.env_model, SampledWorldModel):
        parser.error(f"--model {args.model}: its model is {type(model.env_model).__name__}, not SampledWorldModel")
    return model, args.env or f"MinAtar/{Path(args.model).stem.split('__')[0]}-v1"


def write_result(args: argparse.Namespace, env_id: str, numbers: dict, tag: str = "") -> None:
    """A probe's result file, ``--out``/{model file's stem}[_{tag}].json, with its settings and provenance."""
    result = {"model": args.model, "env_id": env_id, "settings": vars(args), "numbers": numbers, **provenance()}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{Path(args.model).stem}{'_' + tag if tag else ''}.json"
    path.write_text(json.dumps(result, indent=1))
    print(json.dumps(numbers, indent=1))
    print(f"wrote {path}")


def main() -> None:
    parser = play_arguments(__doc__, RESULTS)
    parser.add_argument("--fresh-heads", type=int, default=0, help="updates of re-initialised heads on other play (0: none)")
    parser.add_argument("--tune-heads", type=int, default=0, help="updates of the model's own heads on that play (0: none)")
    parser.add_argument("--train-steps", type=int, default=12000, help="the agent's steps those heads train on")
    parser.add_argument("--train-epsilon", type=float, default=None, help="random actions' share in those steps (default: --epsilon)")
    parser.add_argument("--batch-size", type=int, default=64, help="rows per update of those heads")
    parser.add_argument("--one-cell", action="store_true", help="also draw with model_kwargs one_cell (numbers['drawn_one_cell'])")
    parser.add_argument("--tag", default="", help="appended to the result file's name")
    args = parser.parse_args()
    model, env_id = load_sampling_model(args, parser)
    dynamics = model.env_model.dynamics
    if dynamics.event_first:
        parser.error(f"--model {args.model}: its model draws the event first (event_first), it has no heads reading the frames")
    data = play(model, env_id, args.steps, args.epsilon, args.seed)
    frames, next_frames = data["frames"].float(), data["next_frames"].float()
    inputs = (frames, data["previous_actions"], data["actions"], data["episode_steps"])
    real_reward, real_end = data["rewards"] != 0, data["terminated"]
    numbers: dict = {"transitions": len(real_reward), "real_rewards": int(real_reward.sum()), "real_ends": int(real_end.sum())}

    def judge_heads(heads: OutcomeMixture, calibrated: bool) -> dict[str, int]:
        with th.no_grad():
            logits = heads.outcome_logits(frames[:, -1], next_frames, data["actions"], data["episode_steps"])
            reward, ended = heads.decide(*logits, calibrated=calibrated)
        called = reward != 0  # MinAtar's rewards are never negative: a call is a +1
        return {
            "rewards_called": int(called.sum()),
            "rewards_called_right": int((called & real_reward).sum()),
            "ends_called": int(ended.sum()),
            "ends_called_right": int((ended & real_end).sum()),
            "rewards_called_at_real_ends": int((called & real_end).sum()),
        }

    numbers["heads_as_trained"], numbers["heads_calibrated"] = judge_heads(dynamics, False), judge_heads(dynamics, True)
    if args.fresh_heads or args.tune_heads:
        train_epsilon = args.epsilon if args.train_epsilon is None else args.train_epsilon
        other = play(model, env_id, args.train_steps, train_epsilon, args.seed + 1)
        for key, updates, reset in (("heads_fresh", args.fresh_heads, True), ("heads_tuned", args.tune_heads, False)):
            if updates:
                heads = train_heads(dynamics, other, updates, args.seed, reset, args.batch_size)
                numbers[key] = {"updates": updates, "train_steps": args.train_steps, **judge_heads(heads, False)}

    def judge_draws() -> dict:
        """One step drawn from the model at every state: its frames against the real ones, and its rewards."""
        with th.no_grad():
            frame, reward, ended, _ = dynamics.sample(*inputs, generator=th.Generator().manual_seed(args.seed))
        exact, drawn_reward = (frame == next_frames).flatten(1).all(1), reward != 0
        return {
            "frames_exact": round(exact.double().mean().item(), 4),
            "frames_exact_at_real_rewards": round(exact[real_reward].double().mean().item(), 4) if real_reward.any() else None,
            "rewarded": int(drawn_reward.sum()),
            "rewarded_at_real_rewards": int((drawn_reward & real_reward).sum()),
            "rewarded_at_real_ends": int((drawn_reward & real_end).sum()),
            "ended": int(ended.sum()),
            "ended_at_real_ends": int((ended & real_end).sum()),
        }

    if not (args.one_cell and isinstance(dynamics, SampledDynamics)):
        numbers["drawn"] = judge_draws()
    else:
        trained_one_cell = dynamics.one_cell
        dynamics.one_cell = False  # "drawn": every cell by its mode
        numbers["drawn"] = judge_draws()
        # the same draws with one_cell: the channels the model learned if it was trained with the setting, else those
        # with one cell in every real next frame of this play
        if not trained_one_cell:
            dynamics.register_buffer("single_cell", (next_frames.flatten(2).sum(2) == 1).all(0))
            dynamics.register_buffer("frames_learned", th.tensor(len(next_frames)))
        dynamics.one_cell = True
        numbers["one_cell_channels"] = dynamics.single_cell.nonzero().flatten().tolist()
        numbers["one_cell_channels_from"] = "the model's training" if trained_one_cell else "this play"
        numbers["drawn_one_cell"] = judge_draws()
    write_result(args, env_id, numbers, args.tag)


if __name__ == "__main__":
    main()
