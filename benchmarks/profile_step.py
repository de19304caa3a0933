"""
Wall-clock per real step, DynaDQN (default settings) against DQN, measured side by side in one process,
and where DynaDQN's time goes: model training, validator training, planning, Q-learning (issue: evidence, section 2).

    python benchmarks/profile_step.py [--env MinAtar/Breakout-v1] [--steps 5000] [--protocol strong] [--stage 3] [--threads 1] [--repeats 3]
Writes benchmarks/results/profile_<env>.json and .md (``profile_<env>_strong.*`` at the strong protocol: both
methods with zoo_configs/dyna_dqn_strong.yml's settings, learning and model learning from step 1000;
``_sampled`` with zoo_configs/dyna_dqn_sampled.yml's, the sampling world model against the same DQN).
``--method M`` lays a benchmark method's switches (benchmarks/methods.py) over DynaDQN's settings, for the cost of a
variant at its working point (``_<M>`` in the names; its ``ground_truth_metrics``, a measurement beside training,
is left off); the DQN side stays the protocol's.
Both methods run at torch's default thread count (one per core), or at ``--threads N`` (``_threads<N>`` in the names):
the model's convolutions and 3,200 x 256 layers use a second core, DQN's small Q-updates hardly do.
5k steps stay in the model curriculum's first stage (1-step predictions); ``--stage 2`` or ``3`` starts the model
there (3- and 5-step predictions, at that stage's batch size), which is what later real steps of a long run cost
(``_stage<N>`` in the file names).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from machine import commit, describe_machine
from methods import METHODS
from torch.utils.flop_counter import FlopCounterMode

from sb3_dyna import DynaDQN, make_atari_vec_env, make_minatar_env
from sb3_dyna.settings import grouped, merged
from sb3_dyna.trainer import DynamicsTrainer

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"


class Timer:
    """Accumulates the seconds spent in wrapped methods while ``active`` (the DynaDQN runs, not the DQN ones)."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.active = False

    def wrap(self, owner, name: str, label: str) -> None:
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                if self.active:
                    self.seconds[label] = self.seconds.get(label, 0.0) + time.perf_counter() - start

        setattr(owner, name, timed)


def model_update_compute(model: DynaDQN, stage: int, seconds_per_update: float) -> dict[str, float]:
    """
    How close the model's updates run to this core's speed: the floating-point work of one model gradient step
    (forward and backward of eq. 4 at the stage's horizon and batch size, counted by ``FlopCounterMode``), the rate
    the timed run reached, and a bare matmul's rate with the shape of the model's largest linear layer at that batch.
    """
    horizon, batch_size = (
        model.settings.model_training.curriculum[stage - 1],
        int(model.settings.per_stage(model.settings.model_training.batch_size)[stage - 1]),
    )
    trainer = model.trainer
    w = trainer._tensors(trainer.recent_buffer.sample(batch_size, horizon, np.random.default_rng(0), context_frames=trainer.context_frames))
    with FlopCounterMode(display=False) as counter:
        model.env_model.loss(w).loss.backward()
    model.env_model.zero_grad()
    gflop = counter.get_total_flops() / 1e9
    largest = max((m for m in model.env_model.modules() if isinstance(m, th.nn.Linear)), key=lambda m: m.weight.numel())
    a = th.randn(batch_size, largest.in_features, device=model.device)
    b = th.randn(largest.in_features, largest.out_features, device=model.device)
    sync = th.cuda.synchronize if model.device.type == "cuda" else (lambda: None)
    repeats = 200
    for _ in range(20):
        a @ b
    sync()
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    sync()
    matmul_rate = 2 * a.numel() * largest.out_features * repeats / (time.perf_counter() - start) / 1e9
    return {
        "gflop_per_model_update": round(gflop, 3),
        "ms_per_model_update": round(seconds_per_update * 1e3, 1),
        "model_gflop_per_s": round(gflop / seconds_per_update, 1),
        "bare_matmul_gflop_per_s": round(matmul_rate, 1),
        "bare_matmul_shape": [batch_size, largest.in_features, largest.out_features],
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--env", default="MinAtar/Breakout-v1")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--protocol", choices=("defaults", "strong", "sampled"), default="defaults")
    parser.add_argument("--stage", type=int, choices=(1, 2, 3), default=1, help="the model curriculum stage to train at")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs of each method, alternating (the ratio is of medians)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads for both methods (default: torch's, one per core)")
    parser.add_argument(
        "--method",
        choices=sorted(METHODS),
        default=None,
        metavar="METHOD",
        help="a benchmark method whose switches DynaDQN runs with (benchmarks/methods.py), over the protocol's settings",
    )
    args = parser.parse_args()
    if args.repeats < 1 or (args.threads is not None and args.threads < 1):
        parser.error(f"--repeats ({args.repeats}) and --threads ({args.threads}) must be at least 1")
    configs = {"strong": "dyna_dqn_strong.yml", "sampled": "dyna_dqn_sampled.yml"}
    if args.method is not None and METHODS[args.method].config != configs.get(args.protocol):
        parser.error(
            f"--method {args.method} runs on zoo_configs/{METHODS[args.method].config}: give the --protocol whose config "
            f"that is ({', '.join(f'{p}: {c}' for p, c in configs.items())})"
        )
    if args.threads is not None:
        th.set_num_threads(args.threads)
    minatar = args.env.startswith("MinAtar/")
    make = (lambda: make_minatar_env(args.env, seed=0)) if minatar else (lambda: make_atari_vec_env(args.env, seed=0))
    policy = "MinAtarPolicy" if minatar else "CnnPolicy"
    common = dict(seed=0, buffer_size=50_000, learning_starts=1000)
    if args.protocol in ("strong", "sampled"):
        import yaml

        from sb3_dyna.zoo import ZOO_KEYS

        entry = yaml.safe_load((ROOT / "zoo_configs" / configs[args.protocol]).read_text())[args.env]
        common = {**{k: v for k, v in entry.items() if k not in ZOO_KEYS}, **common, "model_learning_starts": 1000}

    # the stage from the first model update: every earlier switch at 0 updates, every later one never reached
    switches = tuple(0 if index < args.stage - 1 else 10**9 for index in range(2))
    dqn_settings = {**common, "planning_horizon": 0}
    dyna_settings = {"model_learning_starts": 1000, **common, "model_curriculum_switch": switches}
    if args.protocol == "sampled":  # the sampling model trains on 1-step windows only: no curriculum to start in
        dyna_settings = {"model_learning_starts": 1000, **common}
    if args.method is not None:
        method_switches = {k: v for k, v in METHODS[args.method].switches.items() if k != "ground_truth_metrics"}
        dyna_settings = merged(dyna_settings, method_switches)
    # The process's one-time costs (kernel setup, lazy imports, allocator growth) fall on whichever run comes first:
    # 5k MinAtar steps of DQN took 16.8 s as a process's first run and 10.9 s as its next, so a first, timed DQN run
    # made DynaDQN look cheaper than it is. Both methods run untimed first, through Q-, model and validator
    # updates and a planning round.
    warmup_steps = min(args.steps, common["learning_starts"] + 1000)
    DynaDQN(policy, make(), **grouped(dqn_settings)).learn(warmup_steps)
    DynaDQN(policy, make(), **grouped(dyna_settings)).learn(warmup_steps)
    timer = Timer()
    timer.wrap(DynamicsTrainer, "train_model", "model training")
    timer.wrap(DynamicsTrainer, "train_validator", "validator training")
    timer.wrap(DynaDQN.__mro__[1], "train", "Q-learning")
    # Timings of one run on this machine vary by a fifth (5k DQN steps: 4.4 and 5.5 s in two processes, both alone):
    # the methods alternate, and the ratio is of their medians
    dqn_runs, dyna_runs = [], []
    for _ in range(args.repeats):
        start = time.perf_counter()
        DynaDQN(policy, make(), **grouped(dqn_settings)).learn(args.steps)
        dqn_runs.append(time.perf_counter() - start)
        model = DynaDQN(policy, make(), **grouped(dyna_settings))
        timer.wrap(model, "plan", "planning")
        timer.active = True
        start = time.perf_counter()
        model.learn(args.steps)
        dyna_runs.append(time.perf_counter() - start)
        timer.active = False
    dqn_seconds, dyna_seconds = float(np.median(dqn_runs)), float(np.median(dyna_runs))
    shares = {label: round(seconds / sum(dyna_runs), 3) for label, seconds in timer.seconds.items()}
    shares["environment and the rest"] = round(1 - sum(shares.values()), 3)
    # a run shorter than learning starts plus one model round trains no model: nothing to measure
    model_updates = model.n_model_updates * args.repeats
    compute = model_update_compute(model, args.stage, timer.seconds["model training"] / model_updates) if model_updates else None
    result = {
        "env": args.env,
        "steps": args.steps,
        "method": args.method,
        "dyna_settings": dyna_settings,
        "curriculum_stage": args.stage,
        "model_curriculum_k": model.settings.model_training.curriculum[args.stage - 1],
        "dqn_seconds": round(dqn_seconds, 1),
        "dyna_seconds": round(dyna_seconds, 1),
        "dqn_runs_seconds": [round(t, 1) for t in dqn_runs],
        "dyna_runs_seconds": [round(t, 1) for t in dyna_runs],
        "dyna_over_dqn_per_real_step": round(dyna_seconds / dqn_seconds, 2),
        "dyna_time_shares": shares,
        "imagined": model.n_imagined,
        "model_updates": model.n_model_updates,
        "warmup_steps": warmup_steps,
        "model_update_compute": compute,
        "machine": describe_machine(),
        "commit": commit(),
        "command": " ".join(["python", *sys.argv]),
    }
    name = (
        args.env.replace("/", "-")
        + ({"strong": "_strong", "sampled": "_sampled"}.get(args.protocol, ""))
        + (f"_{args.method}" if args.method is not None else "")
        + (f"_stage{args.stage}" if args.stage > 1 else "")
        + (f"_threads{args.threads}" if args.threads is not None else "")
    )
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"profile_{name}.json").write_text(json.dumps(result, indent=2))
    lines = (
        [
            f"# Wall-clock per real step on {args.env}, {args.steps} steps, {args.protocol} settings"
            + (f" with {args.method}'s switches" if args.method is not None else "")
            + f", model curriculum stage {args.stage} "
            f"({result['model_curriculum_k']}-step predictions)",
            "",
            f"Command: `{result['command']}`",
            "",
            f"DQN {result['dqn_seconds']} s, DynaDQN {result['dyna_seconds']} s: ratio {result['dyna_over_dqn_per_real_step']} "
            f"(medians of {args.repeats} alternating runs each, {result['dqn_runs_seconds']} and {result['dyna_runs_seconds']} s, after an untimed "
            f"{warmup_steps:,}-step warm-up run of each in the same process; {th.get_num_threads()} torch threads)",
            "",
            "| part of DynaDQN's time | share |",
            "|---|---|",
        ]
        + [f"| {k} | {v:.1%} |" for k, v in shares.items()]
        + (
            [
                "",
                f"One model update: {compute['gflop_per_model_update']} GFLOP (forward and backward), {compute['ms_per_model_update']} ms in the "
                f"timed run, {compute['model_gflop_per_s']} GFLOP/s; a bare {' x '.join(map(str, compute['bare_matmul_shape']))} matmul "
                f"(the model's largest layer) runs at {compute['bare_matmul_gflop_per_s']} GFLOP/s here",
            ]
            if compute
            else []
        )
    )
    (RESULTS / f"profile_{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
