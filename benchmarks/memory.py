"""
Memory per stored transition and the buffers' total size at the default and the paper's buffer sizes
(issue: evidence, section 2). Sizes are the NumPy arrays' allocated bytes (``nbytes``); the resident memory
of a run approaches them as the buffers fill.

    python benchmarks/memory.py
Writes benchmarks/results/memory.json and memory.md.
"""

import json
import platform
import sys
from pathlib import Path

import numpy as np
import psutil
from stable_baselines3.common.envs import FakeImageEnv

from sb3_dyna import DynaDQN, make_minatar_env

RESULTS = Path(__file__).resolve().parent / "results"


def buffer_bytes(buffer) -> int:
    return sum(value.nbytes for value in vars(buffer).values() if isinstance(value, np.ndarray))


def main() -> None:
    rows = []
    cases = {
        "Atari 4x84x84 uint8": lambda size: DynaDQN("CnnPolicy", FakeImageEnv(screen_height=84, screen_width=84, n_channels=4), frame_stack=4, buffer_size=size),
        "MinAtar Breakout 4x10x10": lambda size: DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), buffer_size=size),
    }
    for name, build in cases.items():
        model = build(1000)  # per-transition cost from a small buffer
        replay_per = buffer_bytes(model.replay_buffer) / model.replay_buffer.buffer_size
        recent_per = buffer_bytes(model.recent_buffer) / model.recent_buffer.capacity
        for label, size in (("default", 100_000), ("paper", 500_000)):
            rows.append({"observation": name, "buffer": label, "replay_buffer_size": size, "replay_bytes_per_transition": round(replay_per),
                         "replay_total_gb": round(replay_per * size / 1e9, 3), "recent_buffer_size": 10_000,
                         "recent_bytes_per_transition": round(recent_per), "recent_total_gb": round(recent_per * 10_000 / 1e9, 3)})  # fmt: skip
        print(rows[-2:], flush=True)
    result = {"machine": {"cpu": platform.processor() or platform.machine(), "ram_gb": round(psutil.virtual_memory().total / 1e9, 1)},
              "command": " ".join(["python", *sys.argv]), "rows": rows}  # fmt: skip
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "memory.json").write_text(json.dumps(result, indent=2))
    lines = ["# Buffer memory", "", f"Command: `{result['command']}`", "",
             "| observation | buffer | replay size | replay bytes/transition | replay total (GB) | recent bytes/transition | recent total (GB) |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    lines += [f"| {r['observation']} | {r['buffer']} | {r['replay_buffer_size']} | {r['replay_bytes_per_transition']} | {r['replay_total_gb']} | {r['recent_bytes_per_transition']} | {r['recent_total_gb']} |" for r in rows]
    (RESULTS / "memory.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
