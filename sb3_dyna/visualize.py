"""
Pictures of what the model imagines: imagined vs real frames from the same start state (paper Figs. 7-8), and for
a sampling model, the next steps it draws from one state beside the ones the game can produce.
"""

from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from sb3_dyna.buffers import Windows
from sb3_dyna.dyna_dqn import DynaDQN
from sb3_dyna.emulator import MinAtarEmulator, make_emulator
from sb3_dyna.frames import FrameSpec
from sb3_dyna.simulators import LearnedSimulator


@dataclass
class ImaginedVsReal:
    """A K-step rollout of the model beside the real environment, driven by the same actions."""

    real: np.ndarray  # (K, *frame_shape), the real next frames
    imagined: np.ndarray  # (K, *frame_shape), the model's frames, fed back into the model
    scores: np.ndarray  # (K,), validator probability of each imagined frame (nan without validator)
    actions: np.ndarray  # (K,)
    squared_error: np.ndarray  # (K,), mean squared error per frame on the stored scale


class EpisodeContext:
    """
    What a model with memory (``WorldModel.context_frames``) reads besides the observation, kept while one real
    environment plays: its last frames, the previous action and the episode step, as the recent buffer would give
    them. At an episode start the first frame repeats and the previous action is 0, as in the buffer.

    :param spec: the frame layout
    :param frames: how many frames before the newest one to keep (the model's ``context_frames``)
    """

    def __init__(self, spec: FrameSpec, frames: int) -> None:
        self.spec, self.frames = spec, frames
        self.history: deque[np.ndarray] = deque(maxlen=frames + 1)
        self.previous_action, self.episode_step = 0, 0

    def reset(self, obs: np.ndarray) -> None:
        """The episode begins at ``obs`` (one environment's observation, batch dimension of 1)."""
        newest = np.asarray(self.spec.newest(np.asarray(obs).reshape(1, *self.spec.obs_shape)))[0]
        self.history.clear()
        self.history.extend([newest] * (self.frames + 1))
        self.previous_action, self.episode_step = 0, 0

    def step(self, action: int, next_obs: np.ndarray, done: bool) -> None:
        """The environment took ``action`` and is now at ``next_obs`` (after an automatic reset when ``done``)."""
        if done:
            self.reset(next_obs)
            return
        self.history.append(np.asarray(self.spec.newest(np.asarray(next_obs).reshape(1, *self.spec.obs_shape)))[0])
        self.previous_action, self.episode_step = int(action), self.episode_step + 1

    def windows(self, device: th.device) -> Windows:
        """The context of the current state as one start window on ``device`` (its transition fields empty)."""
        if not self.history:
            raise ValueError("EpisodeContext.reset(obs) must see the episode's first observation")
        empty = np.zeros((1, 0), dtype=np.float32)
        return Windows(
            obs=np.asarray(self.history[-1])[None],
            reward_history=np.zeros((1, max(self.spec.n_stack - 1, 0)), dtype=np.float32),
            previous_actions=np.array([self.previous_action]),
            actions=empty.astype(np.int64),
            rewards=empty,
            next_frames=np.zeros((1, 0, *self.spec.frame_shape), dtype=np.asarray(self.history[-1]).dtype),
            terminations=empty.astype(bool),
            history=np.asarray(list(self.history)[:-1]).reshape(1, self.frames, *self.spec.frame_shape),
            episode_steps=np.array([self.episode_step]),
        ).to(device)


def imagine_beside_real(model: DynaDQN, env: VecEnv, horizon: int, warmup_steps: int = 60) -> ImaginedVsReal:
    """
    Play ``warmup_steps`` greedy steps in ``env`` (one environment), then roll the model out ``horizon``
    steps from the reached state while stepping the real environment with the same greedy actions.

    :param model: a trained DynaDQN with planning
    :param env: a VecEnv with one environment, wrapped like the training env
    :param horizon: K
    :param warmup_steps: real steps before the start state, so that the start is not a reset screen
    """
    env = DynaDQN._wrap_env(env, verbose=0, monitor_wrapper=False)  # channel-first, as in training
    obs, context = _warm_up(model, env, warmup_steps)
    return rollout_beside_real(model, env, obs, horizon, context=context)


def _warm_up(model: DynaDQN, env: VecEnv, steps: int) -> tuple[np.ndarray, EpisodeContext]:
    """``steps`` greedy steps from a reset of the wrapped ``env``: the observation reached and its context."""
    obs = np.asarray(env.reset())
    context = EpisodeContext(model.frame_spec, getattr(model.env_model, "context_frames", None) or 0)
    context.reset(obs)
    for _ in range(steps):
        action = model.predict(obs, deterministic=True)[0]
        stepped, _, dones, _ = env.step(action)
        obs = np.asarray(stepped)
        context.step(int(action[0]), obs, bool(dones[0]))
    return obs, context


def rollout_beside_real(
    model: DynaDQN,
    env: VecEnv,
    obs: np.ndarray,
    horizon: int,
    epsilon: float = 0.0,
    rng: np.random.Generator | None = None,
    context: EpisodeContext | None = None,
) -> ImaginedVsReal:
    """
    Roll the model out from ``obs``, the current observation of ``env``, while stepping ``env`` with the same
    actions (epsilon-greedy on the Q-network): the emulator is the exact ground truth of every imagined frame.
    The rollout ends at ``horizon`` or where the real episode ends, since no ground truth exists beyond it.

    :param model: a trained DynaDQN with planning
    :param env: a VecEnv with one environment, already wrapped as in training (``DynaDQN._wrap_env``)
    :param obs: the observation ``env`` is at
    :param horizon: K
    :param epsilon: probability of a uniformly random action
    :param rng: source of the random actions (needed when ``epsilon > 0``)
    :param context: the frames, previous action and episode step that led to ``obs``, for a model with memory
        (``WorldModel.context_frames``, e.g. ``SampledWorldModel``); kept by the caller while it played
    """
    if epsilon > 0 and rng is None:
        raise ValueError(f"epsilon={epsilon}: random actions need rng=np.random.default_rng(seed)")
    if model.env_model is None:
        raise ValueError("rollout_beside_real draws a learned model's frames: the model plans with the emulator")
    world_model, n_actions = model.env_model, int(model.action_space.n)  # type: ignore[attr-defined]
    spec, device = model.frame_spec, model.device
    stack = th.as_tensor(obs, device=device).reshape(1, *spec.obs_shape)
    needs_context = getattr(world_model, "context_frames", None) is not None
    if needs_context and context is None:
        raise ValueError(
            f"{type(world_model).__name__} reads the frames before the observation: pass context=EpisodeContext(...), "
            "reset at the episode's first observation and stepped with every action since"
        )
    # no rewards inside the stack yet (a rollout's own memory starts from them)
    rewards = th.zeros(1, max(spec.n_stack - 1, 0), device=device)
    state = LearnedSimulator(world_model).start(stack, rewards, None, None if context is None else context.windows(device))
    real, imagined, scores, actions = [], [], [], []
    world_model.eval()
    with th.inference_mode():
        for _ in range(horizon):
            if rng is not None and epsilon > 0 and rng.random() < epsilon:
                action = th.as_tensor([rng.integers(n_actions)], device=device)
            else:
                action = model.q_net(state.obs).argmax(dim=1)
            step = world_model.step(state, action)
            frame = step.frame
            score = model.validator.probability(spec.context(state.obs), frame, action) if model.validator else th.tensor([np.nan])
            next_obs, _, dones, infos = env.step(action.cpu().numpy())
            true_next = infos[0]["terminal_observation"][None] if dones[0] else next_obs
            real.append(spec.newest(np.asarray(true_next).reshape(1, *spec.obs_shape))[0])
            imagined.append(frame[0].cpu().numpy())
            scores.append(float(score[0]))
            actions.append(int(action[0]))
            state = step.next_state
            if dones[0]:
                break
    real_arr, imagined_arr = np.stack(real), np.stack(imagined)
    error = ((real_arr.astype(np.float64) - imagined_arr) ** 2).reshape(len(real_arr), -1).mean(axis=1)
    return ImaginedVsReal(real_arr, imagined_arr, np.array(scores), np.array(actions), error)


@dataclass
class Outcome:
    """One distinct next step (frame, clipped reward, termination) and its share of the draws."""

    frame: np.ndarray  # (*frame_shape) uint8
    reward: float
    terminated: bool
    count: int  # draws that gave it
    share: float
    valid: bool  # a model's outcome: one of the emulator's draws (the emulator's own: True)


@dataclass
class DrawnOutcomes:
    """A sampling model's next steps from one real state beside the game's, the same action for all draws."""

    start: np.ndarray  # (*frame_shape) the newest real frame
    action: int
    model: list[Outcome]  # distinct outcomes, the most drawn first
    emulator: list[Outcome]
    valid_share: float  # share of the model's draws that are one of the emulator's outcomes
    unseen_mass: float  # the emulator's outcomes drawn once, over its draws (Good-Turing: what the draws missed)
    channel_names: list[str]  # what each frame channel shows (the game's object kinds)


def _grouped(frames: np.ndarray, rewards: np.ndarray, terminated: np.ndarray, known: set | None) -> list[Outcome]:
    """The distinct (frame, reward, termination) of the draws, the most drawn first; valid where in ``known`` (None: all)."""
    counts: dict[tuple[bytes, float, bool], int] = {}
    first: dict[tuple[bytes, float, bool], int] = {}
    for i, key in enumerate(zip((f.tobytes() for f in frames), rewards.tolist(), terminated.tolist(), strict=True)):
        counts[key] = counts.get(key, 0) + 1
        first.setdefault(key, i)
    ordered = sorted(counts, key=lambda key: -counts[key])
    return [
        Outcome(frames[first[key]], key[1], key[2], counts[key], counts[key] / len(frames), known is None or key in known)
        for key in ordered
    ]


def draw_outcomes(model: DynaDQN, env: VecEnv, draws: int = 64, warmup_steps: int = 60, seed: int = 0) -> DrawnOutcomes:
    """
    Play ``warmup_steps`` greedy steps in ``env`` (one MinAtar environment), then take the greedy action from the
    reached state ``draws`` times in the model (one batch, fresh latent draws) and ``draws`` times in the emulator
    restored to the state with fresh random numbers (``Emulator.redraw``), and group both into distinct outcomes.
    A model's outcome is valid when the emulator drew it (``ValidityJudge``'s rule, frames compared exactly).

    :param model: a trained DynaDQN whose model samples (``model_class=SampledWorldModel``), on binary frames
    :param env: a VecEnv with one MinAtar environment, wrapped like the training env
    :param draws: draws of each side (the emulator's unseen mass says whether they cover its outcomes)
    :param warmup_steps: real greedy steps before the state, so that it is not a reset screen
    :param seed: seeds the model's latent draws (torch's generators are left as they were) and the emulator's
    :return: both sides' distinct outcomes, the share of the model's draws that is valid, the emulator's unseen mass
    """
    spec = model.frame_spec
    if model.env_model is None or spec.kind != "binary" or not spec.is_image:
        raise ValueError("draw_outcomes compares a learned model's binary image frames (MinAtar) with the emulator's exactly")
    env = DynaDQN._wrap_env(env, verbose=0, monitor_wrapper=False)
    emulator = make_emulator(env)
    if not isinstance(emulator, MinAtarEmulator):
        raise ValueError(f"draw_outcomes redraws a MinAtar game's random numbers; {type(emulator).__name__} cannot")
    obs, context = _warm_up(model, env, warmup_steps)
    act = int(model.predict(obs, deterministic=True)[0][0])
    snapshot, rng = emulator.snapshot(0), np.random.default_rng(seed)
    real = [emulator.step([emulator.redraw(snapshot, int(rng.integers(2**31)))], np.array([act])) for _ in range(draws)]
    real_frames, real_rewards = np.concatenate([r.frames for r in real]), np.clip(np.concatenate([r.rewards for r in real]), -1, 1)
    emulator_outcomes = _grouped(real_frames, real_rewards, np.concatenate([r.terminated for r in real]), None)

    device, world_model = model.device, model.env_model
    one = context.windows(device)
    windows = one._replace(**{k: v.repeat_interleave(draws, 0) for k, v in one._asdict().items() if v is not None})
    stack = th.as_tensor(obs, device=device).reshape(1, *spec.obs_shape).repeat_interleave(draws, 0)
    rewards = th.zeros(draws, max(spec.n_stack - 1, 0), device=device)
    world_model.eval()
    cuda = list(range(th.cuda.device_count())) if th.cuda.is_available() else []  # manual_seed seeds them all
    with th.random.fork_rng(devices=cuda), th.inference_mode():
        th.manual_seed(seed)
        state = LearnedSimulator(world_model).start(stack, rewards, None, windows)
        step = world_model.step(state, th.full((draws,), act, device=device))
    frames = step.frame.to(th.uint8).cpu().numpy()
    known = {(o.frame.tobytes(), o.reward, o.terminated) for o in emulator_outcomes}
    model_outcomes = _grouped(frames, step.reward.clamp(-1, 1).round().cpu().numpy(), step.terminated.cpu().numpy(), known)
    valid = sum(o.share for o in model_outcomes if o.valid)
    singletons = sum(o.count == 1 for o in emulator_outcomes) / draws
    newest = np.asarray(spec.newest(obs.reshape(1, *spec.obs_shape)))[0]
    return DrawnOutcomes(newest, act, model_outcomes, emulator_outcomes, valid, singletons, emulator.channel_names)


def _palette() -> np.ndarray:
    import matplotlib

    return matplotlib.colormaps["tab10"](np.arange(10))[:, :3]


def _coloured(frame: np.ndarray) -> np.ndarray:
    """A binary (C, H, W) frame as an RGB image, one colour per channel (MinAtar's object kinds), black where empty."""
    palette, image = _palette(), np.zeros((*frame.shape[1:], 3))
    for channel in reversed(range(frame.shape[0])):  # the first channels on top (the player, the paddle)
        image[frame[channel] > 0] = palette[channel % len(palette)]
    return image


def save_outcomes(result: DrawnOutcomes, path: str | Path, top: int = 8, title: str = "") -> Path:
    """
    Write a PNG: the start frame, then the emulator's distinct next steps (top row) and the model's (bottom row),
    each with its share of the draws, its reward and termination; the model's in green where the game can produce
    them, red where it cannot. A legend names each channel's colour.

    :param result: ``draw_outcomes``' result
    :param path: where to write the PNG (its folder is made)
    :param top: at most this many outcomes per row, the most drawn
    :param title: the figure's title (default: the unseen mass and the valid share)
    :return: the path written
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    k = max(min(top, max(len(result.model), len(result.emulator))), 1)
    fig, axes = plt.subplots(2, k + 1, figsize=(1.5 * (k + 1), 3.9), squeeze=False)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_frame_on(False)
    axes[0, 0].imshow(_coloured(result.start))
    axes[0, 0].set_title(f"start, a={result.action}", fontsize=8)
    for row, (outcomes, label) in enumerate(((result.emulator, "game"), (result.model, "model"))):
        axes[row, 1].set_ylabel(label)
        for i, outcome in enumerate(outcomes[:k]):
            ax = axes[row, i + 1]
            ax.imshow(_coloured(outcome.frame))
            ax.set_frame_on(True)
            colour = "black" if row == 0 else ("green" if outcome.valid else "red")
            for spine in ax.spines.values():
                spine.set_color(colour)
            events = (f" r={outcome.reward:+.0f}" if outcome.reward else "") + (" end" if outcome.terminated else "")
            ax.set_xlabel(f"{outcome.share:.0%}{events}", fontsize=8, color=colour)
    fig.suptitle(
        title or f"next steps drawn: the game's (unseen mass {result.unseen_mass:.2f}) and the model's ({result.valid_share:.0%} valid)",
        fontsize=9,
    )
    palette = _palette()
    handles = [Patch(color=palette[c % len(palette)], label=name) for c, name in enumerate(result.channel_names)]
    axes[1, 0].legend(handles=handles, loc="center", fontsize=7, frameon=False)
    return _saved(fig, path)


def _saved(fig: Any, path: str | Path) -> Path:
    """Lay out ``fig``, write it as a PNG at ``path`` (its folder made) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _as_image(frame: np.ndarray) -> np.ndarray:
    """A (C, H, W) frame as a grey image: the first channel of pixels, or the max over binary channels."""
    if frame.ndim != 3:
        return frame.reshape(1, -1)
    return frame[0] if frame.max() > 1 else frame.max(axis=0) * 255


def save_strip(result: ImaginedVsReal, path: str | Path, threshold: float = 0.8, title: str = "") -> Path:
    """
    Write a PNG: real frames on top, imagined frames below, the validator's score and the squared
    error under each imagined frame (green: accepted, score > threshold; red: rejected).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(result.real)
    fig, axes = plt.subplots(2, k, figsize=(1.6 * k, 3.9), squeeze=False)
    for i in range(k):
        for row, frames in enumerate((result.real, result.imagined)):
            axes[row, i].imshow(_as_image(frames[i]), cmap="gray", vmin=0, vmax=255)
            axes[row, i].set_xticks([])
            axes[row, i].set_yticks([])
        axes[0, i].set_title(f"t+{i + 1}  a={result.actions[i]}", fontsize=8)
        score = result.scores[i]
        colour = "green" if score > threshold else "red"
        axes[1, i].set_xlabel(f"D={score:.2f}\nmse={result.squared_error[i]:.3g}", fontsize=8, color=colour)
    axes[0, 0].set_ylabel("real")
    axes[1, 0].set_ylabel("imagined")
    fig.suptitle(title or "imagined vs real frames from the same start state", fontsize=10)
    return _saved(fig, path)


def save_gif(result: ImaginedVsReal, path: str | Path, scale: int = 3, duration_s: float = 0.3) -> Path:
    """Write a GIF: real (left) beside imagined (right), one rollout step per frame (needs ``imageio``)."""
    import imageio.v2 as imageio

    images = []
    for real, imagined in zip(result.real, result.imagined, strict=True):
        pair = np.concatenate([_as_image(real), np.full((_as_image(real).shape[0], 2), 255), _as_image(imagined)], axis=1)
        images.append(np.kron(pair, np.ones((scale, scale))).astype(np.uint8))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, images, duration=duration_s, loop=0)  # type: ignore[arg-type]  # a list of frames is what it takes
    return path
