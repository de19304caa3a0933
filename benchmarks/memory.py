"""
Memory per stored transition, the buffers' total size at the default and the paper's buffer sizes, and the
measured peak resident memory of a run with full buffers (issue: evidence, section 2).

Sizes are the NumPy arrays' allocated bytes (``nbytes``). NumPy's zero-filled arrays take physical memory only
as they are written, so each peak-RSS case runs in a fresh process that trains briefly, then writes every row of
both buffers (what a run that has filled them holds) and trains again; its peak resident set size
(``ru_maxrss``) is the figure. A case whose buffers alone exceed 80% of this machine's memory is not run.

    python benchmarks/memory.py
Writes benchmarks/results/memory.json and memory.md.
"""

import json
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import psutil
from machine import describe_machine
from stable_baselines3.common.envs import FakeImageEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

from sb3_dyna import DynaDQN, FrameStackReplayBuffer, make_minatar_env
from sb3_dyna.buffers import ImaginedBuffer

RESULTS = Path(__file__).resolve().parent / "results"


def arrays(buffer) -> list[np.ndarray]:
    """The NumPy arrays a buffer holds, those of a separate imagined buffer included."""
    found = [value for value in vars(buffer).values() if isinstance(value, np.ndarray)]
    store = getattr(buffer, "imagined_store", None)
    return found + (arrays(store) if isinstance(store, ImaginedBuffer) else [])


def buffer_bytes(buffer) -> int:
    return sum(value.nbytes for value in arrays(buffer))


def stacked_atari(size: int, **kwargs) -> DynaDQN:
    """84 x 84 grey frames stacked by VecFrameStack, as make_atari_vec_env gives them."""
    env = VecFrameStack(DummyVecEnv([lambda: FakeImageEnv(screen_height=84, screen_width=84, n_channels=1)]), 4)
    return DynaDQN("CnnPolicy", env, buffer_size=size, **kwargs)


CASES = {
    # SB3's layout: both stacks of every row stored, imagined rows sharing the buffer (the paper's Dyna-Q buffer)
    "Atari 4x84x84 uint8, SB3 layout, imagined rows shared": lambda size: DynaDQN(
        "CnnPolicy",
        FakeImageEnv(screen_height=84, screen_width=84, n_channels=4),
        frame_stack=4,
        buffer_size=size,
        imagined_buffer_size=None,
    ),
    # every setting at its default: each frame once (FrameStackReplayBuffer), imagined transitions in a 10k buffer apart
    "Atari 4x84x84 uint8, defaults (frames stored once)": lambda size: stacked_atari(size),
    "MinAtar Breakout 4x10x10, defaults": lambda size: DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), buffer_size=size),
}
STEPS = 600  # enough for Q-learning, model and validator training and one planning round with the settings below
SHORT = {"learning_starts": 100, "model_learning_starts": 100, "model_train_freq": 100, "planning_freq": 250, "batch_size": 32}


def touch_buffers(model) -> None:
    """Write every row of the replay and recent buffers, as a run that has filled them has."""
    for buffer in (model.replay_buffer, model.recent_buffer):
        written = arrays(buffer)
        if isinstance(buffer, FrameStackReplayBuffer):
            # its episode bookkeeping (steps, history, dones) stays as recorded: ones there would make every row an
            # episode end without a terminal frame; the frames and the imagined buffer are what weigh
            written = [buffer.frames, buffer.actions, buffer.rewards, *arrays(buffer.imagined_store)]
        for value in written:
            value.fill(1)


def measure_peak_rss(name: str, size: int) -> dict:
    """Runs in its own process (``--measure``): a short run, buffers filled, a short run again; peak RSS."""
    model = CASES[name](size)
    for key, value in SHORT.items():
        setattr(model, key, value)
    model.learn(STEPS // 2)
    touch_buffers(model)
    model.learn(STEPS // 2, reset_num_timesteps=False)
    return {"peak_rss_gb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9, 3)}


def main() -> None:
    rows = []
    ram = psutil.virtual_memory().total
    for name, build in CASES.items():
        model = build(1000)  # per-transition cost from a small buffer
        store = getattr(model.replay_buffer, "imagined_store", None)
        imagined = buffer_bytes(store) if store is not None else 0  # a fixed size, whatever the replay size
        replay_per = (buffer_bytes(model.replay_buffer) - imagined) / model.replay_buffer.buffer_size
        recent_per = buffer_bytes(model.recent_buffer) / model.recent_buffer.capacity
        for label, size in (("default", 100_000), ("paper", 500_000)):
            rows.append(
                {
                    "observation": name,
                    "buffer": label,
                    "replay_buffer_size": size,
                    "replay_bytes_per_transition": round(replay_per),
                    "replay_total_gb": round(replay_per * size / 1e9, 3),
                    "imagined_buffer_gb": round(imagined / 1e9, 3),
                    "recent_buffer_size": 10_000,
                    "recent_bytes_per_transition": round(recent_per),
                    "recent_total_gb": round(recent_per * 10_000 / 1e9, 3),
                }
            )
        for row in rows[-2:]:
            if (row["replay_total_gb"] + row["imagined_buffer_gb"] + row["recent_total_gb"]) * 1e9 > 0.8 * ram:
                row["peak_rss_gb"] = f"not run: buffers exceed 80% of {ram / 1e9:.1f} GB"
            else:
                out = subprocess.run(
                    [sys.executable, __file__, "--measure", name, str(row["replay_buffer_size"])],
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout
                row.update(json.loads(out.strip().splitlines()[-1]))
            print(row, flush=True)
    result = {"machine": describe_machine(), "command": " ".join(["python", *sys.argv]), "rows": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "memory.json").write_text(json.dumps(result, indent=2))
    lines = [
        "# Buffer memory",
        "",
        f"Command: `{result['command']}`",
        "",
        f"Peak RSS: a fresh process runs {STEPS} steps ({SHORT}) with every buffer row written half-way.",
        "",
        "| observation | buffer | replay size | replay bytes/transition | replay total (GB) | imagined buffer (GB) | recent bytes/transition | recent total (GB) | peak RSS, full buffers (GB) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['observation']} | {r['buffer']} | {r['replay_buffer_size']} | {r['replay_bytes_per_transition']} | {r['replay_total_gb']} | {r['imagined_buffer_gb']} | {r['recent_bytes_per_transition']} | {r['recent_total_gb']} | {r['peak_rss_gb']} |"
        for r in rows
    ]
    (RESULTS / "memory.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--measure":
        print(json.dumps(measure_peak_rss(sys.argv[2], int(sys.argv[3]))))
    else:
        main()
