"""
What a trained sampling model (``sampled_screen.py --save-model``) draws at the held-out steps where the game
rewards or ends, against the real next frame, channel by channel.

For each kind of step (rewarded, terminal, other): the share of steps where *some* outcome's frame is the real one
(the decoder can draw it), the prior's mass on those outcomes (it does draw it), and the prior-weighted cells each
channel has on where the real frame has them off (extra) and the reverse (missing). The held-out steps are the
screen's own (the same game, seed and split sizes give the same play); ``--split train`` reads the steps the model
was trained on instead.

    python benchmarks/sampled_screen.py --game asterix --tag mix32_diag --save-model asterix_mix32.pt
    python benchmarks/event_frames.py --game asterix --model asterix_mix32.pt [--train 10000 --held-out 2000] [--split train]

A screen of a trained agent's play (``--policy ... [--policy-epsilon E] [--policy-trains]``) is read with the same
flags.
"""

import argparse

import torch as th
from minatar import Environment
from sampled_screen import GAMES, collect, load_policy, policy_arguments

from sb3_dyna.binary_frame_dynamics import SampledDynamics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--game", choices=GAMES, required=True)
    parser.add_argument("--model", required=True, help="the screen's --save-model file")
    parser.add_argument("--train", type=int, default=10_000, help="as the screen's --train")
    parser.add_argument("--held-out", type=int, default=2_000, help="as the screen's --held-out")
    parser.add_argument("--seed", type=int, default=0, help="as the screen's --seed")
    parser.add_argument("--split", choices=("held-out", "train"), default="held-out", help="the steps to read")
    policy_arguments(parser)  # as the screen's
    args = parser.parse_args()
    th.set_num_threads(1)
    saved = th.load(args.model)
    model = SampledDynamics(**saved["kwargs"])
    model.load_state_dict(saved["state_dict"])
    model.eval()
    train, held_out, _ = collect(
        args.game, args.train, args.held_out, model.history, args.seed, load_policy(args), args.policy_epsilon, args.policy_trains
    )
    held = held_out if args.split == "held-out" else train
    channels = sorted(Environment(args.game).env.channels.items(), key=lambda item: item[1])
    with th.inference_mode():  # in chunks: a frame scorer's activations are rows x outcomes x channels x cells
        names = ("frames", "previous_actions", "actions", "episode_steps")
        chunks = [
            model.outcome_frames(*(th.as_tensor(getattr(held, name)[i : i + 512]) for name in names))
            for i in range(0, len(held.actions), 512)
        ]
        log_prior, logits = th.cat([c[0] for c in chunks]), th.cat([c[1] for c in chunks])
    prior, frames, real = log_prior.exp(), logits > 0, th.as_tensor(held.next_frames).bool()[:, None]
    is_real = (frames == real).flatten(2).all(2)  # (n, K): outcome k's frame is the real one
    mass, drawable = (prior * is_real).sum(1), is_real.any(1).float()  # the prior's mass on it; whether any outcome has it

    def expected(cells: th.Tensor) -> th.Tensor:  # (n, K, C, H, W) -> (n, C), weighted by the prior
        return (prior[:, :, None] * cells.flatten(3).sum(3).float()).sum(1)

    extra, missing = expected(frames & ~real), expected(~frames & real)
    rewarded, terminal = th.as_tensor(held.rewards) != 0, th.as_tensor(held.terminated)
    for label, rows in (("rewarded", rewarded), ("terminal", terminal), ("other", ~rewarded & ~terminal)):
        if not rows.any():
            continue
        per_channel = [
            f"{name} +{e:.2f}/-{m:.2f}" for (name, _), e, m in zip(channels, extra[rows].mean(0), missing[rows].mean(0), strict=True)
        ]
        print(
            f"{label}: {int(rows.sum())} steps, some outcome's frame real {drawable[rows].mean():.3f}, the prior's mass on "
            f"the real frame {mass[rows].mean():.3f}; cells extra/missing: {', '.join(per_channel)}"
        )


if __name__ == "__main__":
    main()
