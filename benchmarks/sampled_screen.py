"""
Offline screen of the sampling world model (``sb3_dyna.binary_frame_dynamics.SampledDynamics``) on one MinAtar game: is
each drawn step one the emulator can produce?

Random play (uniform actions) of MinAtar's own ``Environment(game, sticky_action_prob=0.1)``: ``--train``
transitions to fit the model on, then ``--held-out`` further ones, each with a pickle of the environment before
its step. On the held-out states the model draws one step, and the emulator restored from the snapshot draws
``--draws`` outcomes of the same action with fresh RandomStates (sticky action and spawns drawn anew):

- ``valid_1step``: the drawn (frame, reward, terminal) is one of the emulator's draws; ``exact_1step``: it is the
  recorded real step; ``copy_last_exact`` / ``copy_last_valid``: the baselines of repeating the current frame;
  ``unseen_mass``: the Good-Turing estimate (singletons / draws) of the emulator's outcomes the draws missed, mean
  over states (where it is large, ``--draws`` is too few to call a miss invalid);
- ``valid_through_k``: on ``--chains`` held-out states the model is rolled ``--depth`` steps with random actions;
  each step must be one of the draws of the emulator at the chain's current state, and the emulator chain goes on
  from the draw that matched, so the whole imagined chain is one the emulator can produce. With
  ``--policy-chains``, also ``valid_through_k_policy``: the chains follow the ``--policy`` agent's epsilon-greedy
  choices on the drawn frames, as planning's rollouts follow the Q-network;
- ``rewarded_share_imagined`` beside ``rewarded_share_emulator``, and ``rewarded_valid``; ``rewarded_frame_valid``
  (of the rewarded rows, those whose frame alone is one of the draws': the reward, not the frame, is then wrong) and
  ``rewarded_recall`` (of the recorded rewarded steps, those drawn rewarded); the same for terminal rows;
- on Freeway a rewarded step redraws every car, far more outcomes (10^8) than 64 draws cover: a drawn step is
  valid there when a draw is that rewarded step and the drawn frame is in its known support
  (``sb3_dyna.emulator.freeway_scoring_outcome``, as ``ValidityJudge`` online); ``valid_1step_unrewarded``:
  only the states whose draws hold no reward;
- ``bits_per_frame``: held-out -log2 p(real next frame), importance-sampled;
- ``sure_share_{level}`` and ``valid_1step_sure_{level}``: the share of draws whose every cell is at least ``level``
  sure (``model_kwargs`` ``min_cell_confidence``) and how many of those are valid.

    python benchmarks/sampled_screen.py --game breakout [--train 10000 --held-out 2000 --updates 6000] [--tag T]
Writes benchmarks/results/sampled_screen/{game}__{tag}.json (or into --out).
"""

import argparse
import json
import pickle
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch as th
from machine import provenance
from minatar import Environment

from sb3_dyna.binary_frame_dynamics import SampledDynamics
from sb3_dyna.emulator import freeway_scoring_outcome

RESULTS = Path(__file__).resolve().parent / "results" / "sampled_screen"
GAMES = ("breakout", "freeway", "space_invaders", "asterix", "seaquest")
BATCH = 32
SURE_LEVELS = (0.9, 0.99)  # min_cell_confidence levels the one-step numbers report

Outcome = tuple[bytes, float, bool]  # (next frame's bytes, clipped reward, terminal): what validity compares


class Transitions(NamedTuple):
    """Recorded transitions of random play; frames channel-first uint8."""

    frames: np.ndarray  # (n, history, C, H, W): the last frames before the step, oldest first
    previous_actions: np.ndarray  # (n,) int64: the agent's action before (0 at an episode start)
    actions: np.ndarray  # (n,) int64
    episode_steps: np.ndarray  # (n,) int64: frames since the episode began
    next_frames: np.ndarray  # (n, C, H, W)
    rewards: np.ndarray  # (n,) float32, clipped to [-1, 1]
    terminated: np.ndarray  # (n,) bool
    snapshots: list[bytes]  # pickles of the environment before each step (held-out rows only)


# the arrays of a Transitions and their dtypes
ARRAYS = {
    "frames": np.uint8, "previous_actions": np.int64, "actions": np.int64, "episode_steps": np.int64,
    "next_frames": np.uint8, "rewards": np.float32, "terminated": np.bool_,
}  # fmt: skip


def frame_of(env: Environment) -> np.ndarray:
    return np.ascontiguousarray(env.state().transpose(2, 0, 1), dtype=np.uint8)


def outcome(frame: np.ndarray, reward: float, terminal: bool) -> Outcome:
    return frame.astype(np.uint8).tobytes(), float(np.clip(reward, -1.0, 1.0)) + 0.0, bool(terminal)  # + 0.0: no -0.0


def collect(
    game: str,
    n_train: int,
    n_held_out: int,
    history: int,
    seed: int,
    policy: Any = None,
    epsilon: float = 0.05,
    policy_trains: bool = False,
) -> tuple[Transitions, Transitions, int]:
    """``n_train`` then ``n_held_out`` steps of uniformly random play, one environment throughout (no time limit
    but the game's own); the held-out rows keep a snapshot. With ``policy`` (a trained SB3 model of the gym id),
    the held-out steps are its epsilon-greedy play instead, on the states a trained agent plans from; with
    ``policy_trains`` the training steps too (Freeway: random play never scores, so never redraws the cars). Returns
    the two splits and the number of actions."""
    env = Environment(game, sticky_action_prob=0.1)
    env.seed(seed)
    env.reset()
    n_actions = env.num_actions()
    rng = np.random.default_rng(seed)
    frame = frame_of(env)
    window, previous, step = [frame] * history, 0, 0
    cols: dict[str, list[Any]] = {name: [] for name in ARRAYS}
    snapshots: list[bytes] = []
    action_set = minatar_action_set(game) if policy is not None else None
    for i in range(n_train + n_held_out):
        action = int(rng.integers(n_actions))
        if policy is not None and (i >= n_train or policy_trains) and rng.random() >= epsilon:
            action = int(action_set[int(policy.predict(frame[None], deterministic=True)[0][0])])  # type: ignore[index]
        if i >= n_train:
            snapshots.append(pickle.dumps(env, protocol=pickle.HIGHEST_PROTOCOL))
        reward, done = env.act(action)
        frame = frame_of(env)
        row = (np.stack(window), previous, action, step, frame, np.clip(reward, -1, 1), done)
        for name, value in zip(ARRAYS, row, strict=True):
            cols[name].append(value)
        window, previous, step = [*window[1:], frame], action, step + 1
        if done:
            env.reset()
            frame = frame_of(env)
            window, previous, step = [frame] * history, 0, 0
    arrays: dict[str, np.ndarray] = {name: np.asarray(cols[name], dtype=dtype) for name, dtype in ARRAYS.items()}

    def rows(part: slice, part_snapshots: list[bytes]) -> Transitions:
        return Transitions(
            arrays["frames"][part], arrays["previous_actions"][part], arrays["actions"][part], arrays["episode_steps"][part],
            arrays["next_frames"][part], arrays["rewards"][part], arrays["terminated"][part], part_snapshots,
        )  # fmt: skip

    return rows(slice(0, n_train), []), rows(slice(n_train, None), snapshots), n_actions


def minatar_action_set(game: str) -> np.ndarray:
    """The MinAtar action of each of the gym id's actions (its minimal set, or all of them): what maps a trained
    agent's choice into the emulator's action space."""
    from sb3_dyna import make_minatar_env

    gym_id = "MinAtar/" + "".join(word.capitalize() for word in game.split("_")) + "-v1"
    return np.asarray(make_minatar_env(gym_id).envs[0].unwrapped.action_set)  # type: ignore[attr-defined]


def policy_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of a screen of a trained agent's play (``collect``'s ``policy``, ``epsilon``, ``policy_trains``)."""
    parser.add_argument("--policy", default=None, help="a trained model's zip: the held-out steps are its play")
    parser.add_argument("--policy-epsilon", type=float, default=0.05, help="its random actions' share")
    parser.add_argument("--policy-trains", action="store_true", help="the policy plays the training steps too")


def load_policy(args: argparse.Namespace) -> Any:
    """The ``--policy`` zip on the CPU, or None."""
    if not args.policy:
        return None
    from sb3_dyna import DynaDQN

    return DynaDQN.load(args.policy, device="cpu")


def draw_outcomes(snapshot: bytes, action: int, seeds: np.ndarray) -> dict[Outcome, list[Any]]:
    """The emulator restored from ``snapshot`` steps ``action`` once per seed, each with a fresh RandomState
    (MinAtar draws sticky actions and spawns from it). Maps each distinct outcome to [count, the environment after
    its first draw]."""
    outcomes: dict[Outcome, list[Any]] = {}
    for seed in seeds:
        env = pickle.loads(snapshot)
        env.random = np.random.RandomState(int(seed))
        env.env.random = env.random
        reward, done = env.act(action)
        key = outcome(frame_of(env), reward, done)
        if key in outcomes:
            outcomes[key][0] += 1
        else:
            outcomes[key] = [1, env]
    return outcomes


def find_outcome(outcomes: dict[Outcome, list[Any]], key: Outcome, frame: np.ndarray, frame_only: bool = False) -> Any | None:
    """The environment after the draw whose outcome is ``key`` (with ``frame_only``: whose frame is ``frame``),
    or, where a draw is Freeway's rewarded step, that environment set to its outcome showing ``frame`` (the step
    redraws all eight cars, 10^8 outcomes, whose support ``freeway_scoring_outcome`` knows); None if neither."""
    for other, (_, env) in outcomes.items():
        if other == key or (frame_only and other[0] == key[0]):
            return env
    for other, (_, env) in outcomes.items():
        if other[1] == 1.0 and env.env_name == "freeway" and (frame_only or other[1:] == key[1:]):
            # every rewarded draw of the step has the same outcomes: the first one decides
            return freeway_scoring_outcome(pickle.loads(pickle.dumps(env)), frame)
    return None


def to_device(data: Transitions, device: th.device) -> dict[str, th.Tensor]:
    return {name: th.as_tensor(getattr(data, name), device=device) for name in ARRAYS}


def train(
    model: SampledDynamics, data: dict[str, th.Tensor], updates: int, lr: float, seed: int, log_every: int, event_share: float = 0.0
) -> tuple[float, list[dict]]:
    """Adam at ``lr`` on batches of ``BATCH`` training rows, uniform, or with ``event_share`` of each batch drawn
    from the rewarded and terminal rows (oversampling the events); returns the seconds and the loss curve (means
    over each ``log_every`` updates)."""
    optimizer = th.optim.Adam(model.parameters(), lr=lr)
    device, n = data["frames"].device, len(data["frames"])
    generator = th.Generator().manual_seed(seed)
    events = th.nonzero((data["rewards"] != 0) | data["terminated"]).squeeze(1).cpu()
    n_events = round(BATCH * event_share) if len(events) else 0
    curve, sums = [], None
    start = time.perf_counter()
    for update in range(1, updates + 1):
        rows = th.randint(n, (BATCH,), generator=generator)
        if n_events:
            rows[:n_events] = events[th.randint(len(events), (n_events,), generator=generator)]
        rows = rows.to(device)
        parts = model.loss(
            data["frames"][rows], data["previous_actions"][rows], data["actions"][rows], data["episode_steps"][rows],
            data["next_frames"][rows], data["rewards"][rows], data["terminated"][rows],
        )  # fmt: skip
        optimizer.zero_grad(set_to_none=True)
        parts["loss"].backward()
        optimizer.step()
        detached = th.stack([value.detach() for value in parts.values()])
        sums = detached if sums is None else sums + detached  # summed on the device: no sync per update
        if update % log_every == 0 or update == updates:
            window = log_every if update % log_every == 0 else update % log_every
            means = dict(zip(parts, (sums / window).tolist(), strict=True))
            curve.append({"update": update, **{name: round(value, 4) for name, value in means.items()}})
            print(f"  update {update}: " + ", ".join(f"{name} {value:.3f}" for name, value in means.items()), flush=True)
            sums = None
    if device.type == "cuda":
        th.cuda.synchronize()
    return time.perf_counter() - start, curve


def predict(
    model: SampledDynamics, data: dict[str, th.Tensor], generator: th.Generator, batch: int
) -> tuple[list[Outcome], np.ndarray, float]:
    """One drawn step per held-out row, in batches of ``batch``; returns the outcomes, each draw's confidence (its
    least sure cell) and the seconds of the draws (the transfers to the host included)."""
    keys: list[Outcome] = []
    confidences: list[np.ndarray] = []
    model.sample(
        data["frames"][:batch], data["previous_actions"][:batch], data["actions"][:batch], data["episode_steps"][:batch]
    )  # warm-up
    start = time.perf_counter()
    for i in range(0, len(data["frames"]), batch):
        rows = slice(i, i + batch)
        frame, reward, done, confidence = model.sample(
            data["frames"][rows], data["previous_actions"][rows], data["actions"][rows], data["episode_steps"][rows], generator
        )
        confidences.append(confidence.cpu().numpy())
        keys += [
            outcome(f, r, d) for f, r, d in zip(frame.to(th.uint8).cpu().numpy(), reward.cpu().numpy(), done.cpu().numpy(), strict=True)
        ]
    return keys, np.concatenate(confidences), time.perf_counter() - start


def one_step(held_out: Transitions, keys: list[Outcome], confidence: np.ndarray, n_draws: int, rng: np.random.Generator) -> dict[str, Any]:
    """Each drawn step against ``n_draws`` emulator outcomes of its state and action (see the module docstring);
    ``confidence``: each draw's least sure cell (``SampledDynamics.sample``)."""
    n = len(keys)
    valid, exact, frame_valid = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    copy_exact, copy_valid, any_rewarded = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    unseen, distinct = np.zeros(n), np.zeros(n)
    rewarded_draws = terminal_draws = 0
    channels = held_out.next_frames.shape[1]
    # per channel, the cells a drawn frame has on where its nearest draw has them off (extra), and the reverse (missing)
    extra_cells, missing_cells = np.zeros((n, channels)), np.zeros((n, channels))
    for i, key in enumerate(keys):
        outcomes = draw_outcomes(held_out.snapshots[i], int(held_out.actions[i]), rng.integers(2**32, size=n_draws))
        drawn = np.frombuffer(key[0], np.uint8).reshape(held_out.next_frames.shape[1:]).astype(bool)
        nearest = min(
            (np.frombuffer(other[0], np.uint8).reshape(drawn.shape).astype(bool) for other in outcomes),
            key=lambda frame: int((frame != drawn).sum()),
        )
        extra_cells[i], missing_cells[i] = (drawn & ~nearest).sum((1, 2)), (~drawn & nearest).sum((1, 2))
        current = held_out.frames[i, -1]
        valid[i] = find_outcome(outcomes, key, drawn) is not None
        exact[i] = key == outcome(held_out.next_frames[i], held_out.rewards[i], held_out.terminated[i])
        frame_valid[i] = find_outcome(outcomes, key, drawn, frame_only=True) is not None
        copy_exact[i] = np.array_equal(current, held_out.next_frames[i])
        copy_valid[i] = outcome(current, 0.0, False) in outcomes
        any_rewarded[i] = any(other[1] != 0 for other in outcomes)
        unseen[i] = sum(count == 1 for count, _ in outcomes.values()) / n_draws
        distinct[i] = len(outcomes)
        rewarded_draws += sum(count for other, (count, _) in outcomes.items() if other[1] != 0)
        terminal_draws += sum(count for other, (count, _) in outcomes.items() if other[2])
    rewarded = np.array([key[1] != 0 for key in keys])
    terminal = np.array([key[2] for key in keys])

    def share(mask: np.ndarray) -> float | None:
        return float(mask.mean()) if len(mask) else None

    def misses(mask: np.ndarray) -> dict[str, Any] | None:
        """Of the rows in ``mask`` whose frame is no draw's: how many, and per channel the mean cells on that the
        nearest draw has off (``extra``) and off that it has on (``missing``)."""
        wrong = mask & ~frame_valid
        if not wrong.any():
            return None
        mean = {
            name: [round(float(v), 3) for v in cells[wrong].mean(0)] for name, cells in (("extra", extra_cells), ("missing", missing_cells))
        }
        return {"rows": int(wrong.sum()), **mean}

    return {
        "valid_1step": share(valid),
        # the draws the model vouches for at model_kwargs min_cell_confidence = level, and how many of them are valid
        **{f"sure_share_{level}": share(confidence >= level) for level in SURE_LEVELS},
        **{f"valid_1step_sure_{level}": share(valid[confidence >= level]) for level in SURE_LEVELS},
        "exact_1step": share(exact),
        "valid_frame_1step": share(frame_valid),  # the frame alone among the draws' frames: the decoder's part
        "copy_last_exact": share(copy_exact),
        "copy_last_valid": share(copy_valid),
        "unseen_mass": float(unseen.mean()),
        "distinct_outcomes_mean": float(distinct.mean()),
        "single_outcome_share": float((distinct == 1).mean()),
        "valid_1step_unrewarded": share(valid[~any_rewarded]),
        "states_unrewarded": int((~any_rewarded).sum()),
        "valid_1step_rewarded_states": share(valid[any_rewarded]),
        "rewarded_share_imagined": share(rewarded),
        "rewarded_share_emulator": rewarded_draws / (n * n_draws),
        "rewarded_valid": share(valid[rewarded]),
        # which part of a rewarded row is wrong: its frame (then the heads read a wrong transition), or the reward
        "rewarded_frame_valid": share(frame_valid[rewarded]),
        "rewarded_recall": share(rewarded[held_out.rewards[:n] != 0]),  # recorded rewarded steps drawn rewarded
        "rewarded_imagined": int(rewarded.sum()),
        "terminal_share_imagined": share(terminal),
        "terminal_share_emulator": terminal_draws / (n * n_draws),
        "terminal_valid": share(valid[terminal]),
        "terminal_frame_valid": share(frame_valid[terminal]),
        "terminal_recall": share(terminal[held_out.terminated[:n]]),  # recorded terminations drawn terminal
        # where the wrong frames are wrong (cells off the nearest draw, per channel): at events and elsewhere
        "rewarded_frame_misses": misses(rewarded),
        "terminal_frame_misses": misses(terminal),
        "other_frame_misses": misses(~rewarded & ~terminal),
    }


def chains(
    model: SampledDynamics, held_out: Transitions, n_chains: int, depth: int, n_draws: int, n_actions: int,
    rng: np.random.Generator, generator: th.Generator, device: th.device, policy: Any = None,
    action_set: np.ndarray | None = None, epsilon: float = 0.05,
) -> dict[str, Any]:  # fmt: skip
    """
    Roll the model ``depth`` steps from ``n_chains`` held-out states with uniformly random actions, or with
    ``policy``'s epsilon-greedy choice on each drawn frame (``action_set`` maps its actions to MinAtar's), as
    planning's rollouts follow the agent's Q-network. A chain is
    valid through step k when each of its first k steps is one of ``n_draws`` emulator outcomes of the emulator at
    the chain's state with the same action, that state being the one reached by the draw that matched the step
    before (so the imagined chain is a path the emulator can take). A chain whose valid step is terminal has ended:
    the planner stops there, and it counts as valid at every later depth.
    """
    picked = np.sort(rng.choice(len(held_out.actions), size=min(n_chains, len(held_out.actions)), replace=False))
    n = len(picked)
    frames = th.as_tensor(held_out.frames[picked], device=device)
    previous = th.as_tensor(held_out.previous_actions[picked], device=device)
    steps = th.as_tensor(held_out.episode_steps[picked], device=device)
    snapshots = [held_out.snapshots[i] for i in picked]
    going, ended = np.ones(n, bool), np.zeros(n, bool)  # going: valid so far and not ended
    through, ended_by = [], []
    for _ in range(depth):
        actions = rng.integers(n_actions, size=n)
        if policy is not None:
            assert action_set is not None
            greedy = action_set[policy.predict(frames[:, -1].to(th.uint8).cpu().numpy(), deterministic=True)[0]]
            actions = np.where(rng.random(n) >= epsilon, greedy, actions)
        actions_t = th.as_tensor(actions, device=device)
        frame, reward, done, _ = model.sample(frames, previous, actions_t, steps, generator)
        drawn = zip(frame.to(th.uint8).cpu().numpy(), reward.cpu().numpy(), done.cpu().numpy(), strict=True)
        for j, (f, r, d) in enumerate(drawn):
            if not going[j]:
                continue
            outcomes = draw_outcomes(snapshots[j], int(actions[j]), rng.integers(2**32, size=n_draws))
            matched = find_outcome(outcomes, outcome(f, r, d), f)
            if matched is None:
                going[j] = False
            elif d:
                going[j], ended[j] = False, True
            else:
                snapshots[j] = pickle.dumps(matched, protocol=pickle.HIGHEST_PROTOCOL)  # the matching draw goes on
        through.append(float((going | ended).mean()))
        ended_by.append(float(ended.mean()))
        frames = th.cat([frames[:, 1:], frame.to(frames.dtype)[:, None]], 1)
        previous, steps = actions_t, steps + 1
    return {"chains": n, "valid_through_k": through, "ended_by_k": ended_by}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--game", choices=GAMES, required=True)
    parser.add_argument("--train", type=int, default=10_000, help="transitions of random play to train on")
    parser.add_argument("--held-out", type=int, default=2_000, help="further transitions to evaluate on")
    parser.add_argument("--updates", type=int, default=6_000)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--draws", type=int, default=64, help="emulator outcomes drawn per state")
    parser.add_argument("--chains", type=int, default=300, help="held-out states the multi-step chains start from")
    parser.add_argument("--depth", type=int, default=5)
    parser.add_argument(
        "--policy-chains", action="store_true",
        help="also roll the chains with --policy's epsilon-greedy choice on each drawn frame, as planning's rollouts (valid_through_k_policy)",
    )  # fmt: skip
    parser.add_argument("--history", type=int, default=4)
    parser.add_argument("--n-outcomes", type=int, default=32, help="classes of the latent (1: a deterministic model)")
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--time-bits", type=int, default=12)
    parser.add_argument("--time-periods", type=int, default=0, help="the step's phases in every period 3 to this (0: none)")
    parser.add_argument("--reward-weight", type=float, default=10.0)
    parser.add_argument("--event-frame-weight", type=float, default=1.0, help="weight of rewarded and terminal rows' frames")
    parser.add_argument("--termination-weight", type=float, default=10.0)
    parser.add_argument("--event-share", type=float, default=0.0, help="share of each batch drawn from rewarded and terminal rows")
    parser.add_argument("--spread", type=float, default=0.01, help="share of the frame loss every outcome gets")
    parser.add_argument("--frame-prior", type=int, default=0, help="channels of the prior's scorer of each outcome's frame (0: none)")
    parser.add_argument(
        "--event-first", action="store_true", help="draw the step's reward and termination first, then the frame given them"
    )
    parser.add_argument("--head-time-bits", type=int, choices=(0, 1), default=1, help="the outcome heads read the step's bit planes")
    parser.add_argument(
        "--keep-unsure", type=float, nargs="*", default=[],
        help="also judge the same model drawing with model_kwargs keep_unsure at each of these values (numbers['keep_unsure'])",
    )  # fmt: skip
    parser.add_argument(
        "--one-cell",
        action="store_true",
        help="model_kwargs one_cell: channels with one cell in every training frame drawn as their likeliest cell "
        "(the same model is also judged drawing per-cell modes: numbers['without_one_cell'])",
    )
    parser.add_argument("--sample-batch", type=int, default=256, help="rows per sampling call (the timing's batch)")
    parser.add_argument("--log-every", type=int, default=1000)
    policy_arguments(parser)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="auto", help="auto: cuda where available")
    parser.add_argument("--tag", default="default")
    parser.add_argument("--save-model", default=None, help="also save the trained network's state_dict and kwargs here (torch.save)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    device = th.device(("cuda" if th.cuda.is_available() else "cpu") if args.device == "auto" else args.device)

    t0 = time.perf_counter()
    if args.policy_chains and not args.policy:
        parser.error("--policy-chains needs --policy (the trained agent whose choices the chains follow)")
    policy = load_policy(args)
    train_rows, held_out, n_actions = collect(
        args.game, args.train, args.held_out, args.history, args.seed, policy, args.policy_epsilon, args.policy_trains
    )
    collect_s = time.perf_counter() - t0
    _, _, channels, height, width = train_rows.frames.shape
    print(
        f"{args.game}: {args.train} + {args.held_out} transitions in {collect_s:.0f} s; train rewarded "
        f"{(train_rows.rewards != 0).mean():.2%}, terminal {int(train_rows.terminated.sum())}",
        flush=True,
    )

    model_kwargs = {
        "n_channels": channels, "n_actions": n_actions, "height": height, "width": width, "history": args.history,
        "n_outcomes": args.n_outcomes, "hidden": args.hidden, "time_bits": args.time_bits, "time_periods": args.time_periods,
        "reward_weight": args.reward_weight, "termination_weight": args.termination_weight,
        "head_time_bits": bool(args.head_time_bits), "spread": args.spread, "event_frame_weight": args.event_frame_weight,
        "frame_prior": args.frame_prior, "event_first": args.event_first, "one_cell": args.one_cell,
    }  # fmt: skip
    th.manual_seed(args.seed)
    model = SampledDynamics(**model_kwargs).to(device)
    train_s, curve = train(model, to_device(train_rows, device), args.updates, args.lr, args.seed, args.log_every, args.event_share)
    print(f"  trained {args.updates} updates in {train_s:.0f} s", flush=True)
    if args.save_model:
        th.save({"kwargs": model_kwargs, "state_dict": model.state_dict()}, args.save_model)

    model.eval()
    data = to_device(held_out, device)
    chain_action_set = minatar_action_set(args.game) if args.policy_chains else None  # once: it builds an environment

    def judged(calibrated: bool) -> tuple[dict[str, Any], float, float]:
        """The draws of the trained model against the emulator, its heads deciding with or without the loss weights
        undone (``OutcomeMixture.decide``); the same latent draws and actions either way (with ``--event-first``
        the events are drawn, at those probabilities, so the draws differ)."""
        model.calibrated_outcomes = calibrated
        generator = th.Generator(device=device).manual_seed(args.seed)
        keys, confidence, sample_s = predict(model, data, generator, args.sample_batch)
        rng = np.random.default_rng(args.seed + 1)
        t0 = time.perf_counter()
        numbers = one_step(held_out, keys, confidence, args.draws, rng)
        numbers.update(chains(model, held_out, args.chains, args.depth, args.draws, n_actions, rng, generator, device))
        if args.policy_chains:  # after the random chains, which keep their random numbers
            followed = chains(
                model, held_out, args.chains, args.depth, args.draws, n_actions, rng, generator, device, policy,
                chain_action_set, args.policy_epsilon,
            )  # fmt: skip
            numbers["valid_through_k_policy"], numbers["ended_by_k_policy"] = followed["valid_through_k"], followed["ended_by_k"]
        return numbers, sample_s / max(len(keys), 1), time.perf_counter() - t0

    numbers, sample_s, emulator_s = judged(False)
    numbers["keep_unsure"] = {}
    for level in args.keep_unsure:  # the same model, its unsure cells kept from the newest frame (SampledDynamics)
        model.keep_unsure = level
        kept = numbers["keep_unsure"][str(level)] = judged(False)[0]
        print(f"  keep_unsure {level}: valid_1step {kept['valid_1step']:.3f}, rewarded_valid {kept['rewarded_valid']}", flush=True)
    model.keep_unsure = 0.0
    if args.one_cell:  # the same model drawing every cell by its mode
        numbers["one_cell_channels"] = model.single_cell.nonzero().flatten().tolist()  # learned from the training frames
        model.one_cell = False
        modes = numbers["without_one_cell"] = judged(False)[0]
        print(f"  without one_cell: valid_1step {modes['valid_1step']:.3f}, rewarded_valid {modes['rewarded_valid']}", flush=True)
        model.one_cell = True
    numbers["calibrated"] = judged(True)[0]  # the same model, the weights' shift of the decision undone
    # the bits below are the model's with calibrated_outcomes left True: only --event-first's likelihood reads it
    bits = th.cat(
        [
            model.log_likelihood_bits(
                data["frames"][i : i + 128], data["previous_actions"][i : i + 128], data["actions"][i : i + 128],
                data["episode_steps"][i : i + 128], data["next_frames"][i : i + 128],
            )
            for i in range(0, args.held_out, 128)
        ]
    )  # fmt: skip
    numbers["bits_per_frame"] = float(bits.mean())
    numbers.update(
        {
            "train_seconds": round(train_s, 2),
            "seconds_per_1000_sampled_steps": round(sample_s * 1000, 4),
            "collect_seconds": round(collect_s, 2),
            "emulator_check_seconds": round(emulator_s, 2),
            "train_rewarded_share": float((train_rows.rewards != 0).mean()),
            "train_terminals": int(train_rows.terminated.sum()),
            "parameters": sum(p.numel() for p in model.parameters()),
            "final_losses": curve[-1] if curve else None,
        }
    )
    result = {
        "game": args.game,
        "tag": args.tag,
        "settings": {**vars(args), "device": str(device), "batch": BATCH, "model": model_kwargs},
        "numbers": numbers,
        "loss_curve": curve,
        **provenance(),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{args.game}__{args.tag}.json"
    path.write_text(json.dumps(result, indent=1) + "\n")
    summary = ", ".join(
        f"{name} {numbers[name]:.3f}" if isinstance(numbers[name], float) else f"{name} {numbers[name]}"
        for name in ("valid_1step", "exact_1step", "copy_last_exact", "unseen_mass", "valid_1step_unrewarded", "rewarded_share_imagined",
                     "rewarded_share_emulator", "rewarded_valid", "bits_per_frame")
    )  # fmt: skip
    calibrated = numbers["calibrated"]
    print(f"  calibrated heads: valid_1step {calibrated['valid_1step']:.3f}, rewarded_valid {calibrated['rewarded_valid']}, "
          f"terminal_share {calibrated['terminal_share_imagined']:.4f}", flush=True)  # fmt: skip
    chained = "".join(
        f"\n  {name} {[round(v, 3) for v in numbers[name]]}" for name in ("valid_through_k", "valid_through_k_policy") if name in numbers
    )
    print(f"  {summary}{chained}\n  wrote {path}", flush=True)


if __name__ == "__main__":
    main()
