"""
An offline screen of the sampling model on grey Atari frames (``PixelSampledDynamics``): real 84 x 84 frames of
random play, the model trained on the first part, judged one step ahead on the held-out rest beside "copy the last
frame". A step is *valid* when the drawn frame is the console's next frame within the pixel tolerance
(``FrameSpec.frames_match``: ALE cannot redraw its random numbers, so validity is exactness there), with the right
clipped reward and termination; the bits per frame are the model's exact -log2 p(real next frame). Episodes end at
a lost life, as the agent's do (``AtariWrapper``). One torch thread.

    python benchmarks/pixel_screen.py [--game Pong] [--transitions 4000] [--updates 1000]
Writes benchmarks/results/pixel_screen/{game}.json.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from machine import provenance

from sb3_dyna import make_atari_vec_env
from sb3_dyna.frames import FrameSpec
from sb3_dyna.grey_frame_dynamics import PixelSampledDynamics

RESULTS = Path(__file__).resolve().parent / "results" / "pixel_screen"


def random_play(env_id: str, n: int, history: int, seed: int) -> tuple[dict[str, th.Tensor], int]:
    """n transitions of uniform random play: each one's last ``history`` frames (of the agent's 4-frame stacks), the
    previous action, the action, the episode step, the next frame, the clipped reward and whether it ended; and the
    game's number of actions."""
    env = make_atari_vec_env(env_id, seed=seed)
    rng = np.random.default_rng(seed)
    obs, previous, step = env.reset(), 0, 0
    rows: dict[str, list] = {k: [] for k in ("frames", "previous", "actions", "steps", "next", "rewards", "ends")}
    for _ in range(n):
        action = int(rng.integers(env.action_space.n))
        next_obs, reward, done, infos = env.step(np.array([action]))
        last = infos[0]["terminal_observation"] if done[0] else next_obs[0]
        frames = obs[0].transpose(2, 0, 1)[-history:, None].copy()  # (history, 1, 84, 84), oldest first
        seen = min(step + 1, history)  # VecFrameStack pads an episode's first stacks with zeros; the model's
        frames[: history - seen] = frames[history - seen]  # buffer repeats the first frame instead
        rows["frames"].append(frames)
        rows["next"].append(last[..., -1][None])
        rows["previous"].append(previous), rows["actions"].append(action), rows["steps"].append(step)
        truncated = bool(infos[0].get("TimeLimit.truncated", False))  # a time limit is not the game's end
        rows["rewards"].append(float(np.clip(reward[0], -1, 1))), rows["ends"].append(bool(done[0]) and not truncated)
        obs, previous, step = (next_obs, 0, 0) if done[0] else (next_obs, action, step + 1)
    return {k: th.as_tensor(np.asarray(v)) for k, v in rows.items()}, int(env.action_space.n)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--game", default="Pong")
    parser.add_argument("--transitions", type=int, default=4000)
    parser.add_argument("--held-out", type=int, default=500)
    parser.add_argument("--updates", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--learning-rate", type=float, default=1e-3)
    parser.add_argument("--history", type=int, default=2)
    parser.add_argument("--hidden", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)
    th.manual_seed(args.seed)
    env_id = f"{args.game}NoFrameskip-v4"
    data, n_actions = random_play(env_id, args.transitions, args.history, args.seed)
    train, test = slice(0, args.transitions - args.held_out), slice(args.transitions - args.held_out, None)
    model = PixelSampledDynamics(1, n_actions, history=args.history, hidden=args.hidden)
    optimizer = th.optim.Adam(model.parameters(), args.learning_rate)
    rng = np.random.default_rng(args.seed)
    start, curve = time.perf_counter(), []
    for update in range(1, args.updates + 1):
        rows = rng.integers(train.stop, size=args.batch_size)
        parts = model.loss(*(data[k][rows] for k in ("frames", "previous", "actions", "steps", "next", "rewards", "ends")))
        optimizer.zero_grad()
        parts["loss"].backward()
        th.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optimizer.step()
        if update % 100 == 0:
            curve.append({"update": update, "frame_nats": round(float(parts["frame"]), 1)})
            print(f"{update} updates, frame loss {float(parts['frame']):.1f} nats, {time.perf_counter() - start:.0f} s", flush=True)
    train_s = time.perf_counter() - start
    spec = FrameSpec(spaces.Box(0, 255, (1, 84, 84), np.uint8))  # one grey frame: the tolerance of pixel frames
    inputs = [data[k][test] for k in ("frames", "previous", "actions", "steps")]
    real, rewards, ends = data["next"][test], data["rewards"][test], data["ends"][test]
    with th.inference_mode():
        draw = model.sample(*inputs, generator=th.Generator().manual_seed(args.seed))
        bits = model.log_likelihood_bits(*inputs, real)
    frame_ok = spec.frames_match(draw.frame.to(th.uint8), real)
    valid = frame_ok & (draw.reward == rewards) & (draw.terminated == ends)
    copy_last = spec.frames_match(inputs[0][:, -1], real)
    numbers = {
        "held_out": int(args.held_out),
        "valid_one_step": round(float(valid.float().mean()), 4),
        "frame_within_tolerance": round(float(frame_ok.float().mean()), 4),
        "copy_last_within_tolerance": round(float(copy_last.float().mean()), 4),
        "changed_steps": round(float((~copy_last).float().mean()), 4),
        "valid_where_the_frame_changed": round(float(valid[~copy_last].float().mean()), 4) if (~copy_last).any() else None,
        "bits_per_frame": round(float(bits.mean()), 1),
        "rewarded_held_out": int((rewards != 0).sum()),
        "train_s": round(train_s, 1),
        "curve": curve,
    }
    print(json.dumps({k: v for k, v in numbers.items() if k != "curve"}))
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / f"{args.game}.json"
    out.write_text(json.dumps({"env_id": env_id, "settings": vars(args), "numbers": numbers, **provenance()}, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
