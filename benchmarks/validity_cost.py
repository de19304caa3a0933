"""
The cost of ground truth that fits randomness: ``ValidityJudge`` on MinAtar against the judges it replaced, in one
run. Three judges:

- ``whole_snapshot``: the first judge (before commit db86189): every draw loads the snapshot whole, generator
  included, seeds a legacy MT19937, and compares its frame with the prediction as tensors (``FrameSpec.frames_match``);
- ``tensor_compare``: the judge of commit 3173b01: the redraw loads the game without its generator and seeds a PCG64,
  the frames still compared as tensors;
- ``array_compare``: today's, binary frames compared as NumPy arrays (``ValidityJudge.frame_matches``).

Each game's states are snapshots of uniform random play (one every third step). Two kinds of predicted step are
judged from them, as planning meets them: the outcome of another draw of the game (*valid*: most match the first
or second draw) and that outcome with one cell flipped (*invalid*: every one of the 64 draws is spent, as on the
step where a rollout's first invalid frame stops it). The judges alternate in blocks, so load on the machine falls
on all alike; the figure is each kind's median time per judged step and the ratios of the medians. The flipped
frames must be invalid under every judge, and the two judges that share a redraw must give the same verdicts
(asserted); the first judge's random numbers differ, so its verdicts agree in distribution, not step by step. One
torch thread.

    python benchmarks/validity_cost.py [--games Asterix Seaquest] [--states 200] [--blocks 5]
Writes benchmarks/results/validity_cost.json.
"""

import argparse
import json
import pickle
import statistics
import time
from pathlib import Path

import numpy as np
import torch as th
from machine import provenance

from sb3_dyna import make_minatar_env
from sb3_dyna.emulator import MinAtarEmulator, make_emulator
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import ModelState, SimulatedStep
from sb3_dyna.simulators import ValidityJudge

RESULTS = Path(__file__).resolve().parent / "results"


class WholeSnapshotRedraw(MinAtarEmulator):
    """The redraw before this probe's change: every draw loads the snapshot whole, generator included, and seeds a
    legacy MT19937 (the baseline the ratio is against)."""

    def capture(self, state):
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    def redraw(self, snapshot, seed):
        game = pickle.loads(snapshot)
        game.random = np.random.RandomState(seed)
        game.env.random = game.random
        return game


class TensorCompareJudge(ValidityJudge):
    """The judge before binary frames were compared as arrays: one ``FrameSpec.frames_match`` call per draw."""

    def frame_matches(self, predicted, drawn):
        return bool(self.spec.frames_match(th.as_tensor(predicted[None]), th.as_tensor(drawn[None]))[0])


def snapshots_of_random_play(env_id: str, n: int, seed: int = 0):
    """n snapshots of one game's uniform random play (the emulator's own copy, captured every third step; back to
    the first state after an end), their frames, an action for each, and the env and its emulator."""
    env = make_minatar_env(env_id, seed=seed)
    emulator = make_emulator(env)
    rng = np.random.default_rng(seed)
    first = env.reset()[0]
    fresh = emulator.snapshot(0)  # the state that showed ``first``
    game, frame = emulator.restore(fresh), first
    snapshots, frames = [], []
    while len(snapshots) < n:
        if rng.random() < 1 / 3:
            snapshots.append(emulator.capture(game))
            frames.append(frame)
        step = emulator.step([game], rng.integers(env.action_space.n, size=1))
        game, frame = (emulator.restore(fresh), first) if step.terminated[0] else (game, step.frames[0])
    return env, emulator, snapshots, np.stack(frames), rng.integers(env.action_space.n, size=n)


def as_step(frames: np.ndarray, rewards: np.ndarray, terminated: np.ndarray) -> SimulatedStep:
    n = len(rewards)
    state = ModelState(th.as_tensor(frames), th.zeros(n, 0))
    sure = th.ones(n, dtype=th.bool)
    return SimulatedStep(th.as_tensor(frames), th.as_tensor(rewards).clamp(-1, 1), th.as_tensor(terminated), sure, state)


def time_judge(judge_class, emulator, spec, snapshots, observations, actions, step) -> tuple[float, np.ndarray]:
    """Seconds per judged step of a 64-draw judge started from ``snapshots``, and its verdicts."""
    judge = judge_class(emulator, spec, 64, seed=1)
    judge.start(th.as_tensor(observations), th.zeros(len(actions), 0), snapshots)
    start = time.perf_counter()
    valid, _ = judge.judge(th.as_tensor(actions), step)
    return (time.perf_counter() - start) / len(actions), valid.numpy()


def measure(game: str, states: int, blocks: int) -> dict:
    env, emulator, snapshots, observations, actions = snapshots_of_random_play(f"MinAtar/{game}-v1", states)
    spec = FrameSpec(env.observation_space)
    baseline = WholeSnapshotRedraw(env)
    drawn = emulator.step([emulator.redraw(s, 10_000 + i) for i, s in enumerate(snapshots)], actions)
    flipped = drawn.frames.copy()
    flipped[:, 0, 0, 0] ^= 1
    kinds = {"valid": as_step(drawn.frames, drawn.rewards, drawn.terminated), "invalid": as_step(flipped, drawn.rewards, drawn.terminated)}
    judges = {
        "whole_snapshot": (TensorCompareJudge, baseline),
        "tensor_compare": (TensorCompareJudge, emulator),
        "array_compare": (ValidityJudge, emulator),
    }
    times: dict[str, dict[str, list[float]]] = {kind: {name: [] for name in judges} for kind in kinds}
    numbers: dict = {"states": states}
    for kind, step in kinds.items():
        verdicts = {}
        for _ in range(blocks):
            for name, (judge_class, judged_by) in judges.items():
                seconds, verdicts[name] = time_judge(judge_class, judged_by, spec, snapshots, observations, actions, step)
                times[kind][name].append(seconds)
        if kind == "invalid" and any(v.any() for v in verdicts.values()):
            raise AssertionError(f"{game}: a frame with a flipped cell was judged valid")
        if not np.array_equal(verdicts["tensor_compare"], verdicts["array_compare"]):
            raise AssertionError(f"{game} {kind}: the array compare changed a verdict")
        medians = {name: statistics.median(ts) for name, ts in times[kind].items()}
        numbers[kind] = {
            "valid_fraction": {name: float(v.mean()) for name, v in verdicts.items()},
            **{f"ms_per_step_{name}": round(1e3 * m, 3) for name, m in medians.items()},
            "speedup_over_whole_snapshot": round(medians["whole_snapshot"] / medians["array_compare"], 2),
            "speedup_over_tensor_compare": round(medians["tensor_compare"] / medians["array_compare"], 2),
            "blocks_s": {name: [round(t * states, 3) for t in ts] for name, ts in times[kind].items()},
        }
        print(
            f"{game} {kind}: ms per judged step "
            + ", ".join(f"{name} {1e3 * m:.2f}" for name, m in medians.items())
            + f" ({numbers[kind]['speedup_over_tensor_compare']:.2f}x over tensor_compare)"
        )
    return numbers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--games", nargs="+", default=["Asterix", "Seaquest", "Freeway", "SpaceInvaders", "Breakout"])
    parser.add_argument("--states", type=int, default=200)
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--out", default=str(RESULTS / "validity_cost.json"))
    args = parser.parse_args()
    th.set_num_threads(1)
    results = {game: measure(game, args.states, args.blocks) for game in args.games}
    Path(args.out).write_text(json.dumps({"games": results, **provenance()}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
