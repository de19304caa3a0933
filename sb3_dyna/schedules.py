"""Exploration, curriculum and planning-horizon schedules of Dyna-Validator."""

import math
from collections.abc import Sequence

import numpy as np


class SAGreedySchedule:
    """
    SA-greedy exploration: the simulated-annealing cooling schedule of the paper's eq. (2),

    ``eps_n = eps_f + (eps_0 - eps_f) / (1 + exp(beta * (n - N / 5)))``

    where ``n`` is the episode index and ``N`` the total number of episodes.
    Actions are then chosen epsilon-greedily with ``eps_n`` (eq. 3).

    :param initial_eps: ``eps_0``, the exploration rate of the first episodes
    :param final_eps: ``eps_f``, the exploration rate it cools down to
    :param beta: the scale factor ``beta``: how sharp the drop around episode ``N / 5`` is
    """

    def __init__(self, initial_eps: float = 1.0, final_eps: float = 0.01, beta: float = 0.5) -> None:
        for name, value in (("initial_eps", initial_eps), ("final_eps", final_eps)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"SAGreedySchedule: {name}={value} must be in [0, 1]")
        if not beta > 0:
            raise ValueError(f"SAGreedySchedule: beta={beta} must be > 0")
        self.initial_eps = initial_eps
        self.final_eps = final_eps
        self.beta = beta

    def __call__(self, episode: float, total_episodes: float) -> float:
        """
        :param episode: ``n``, the index of the current episode (0 for the first)
        :param total_episodes: ``N``, the number of episodes of the whole run (``math.inf`` when not known yet)
        :return: the exploration rate ``eps_n``
        """
        exponent = self.beta * (episode - total_episodes / 5.0)
        # 1 / (1 + e^x) written so that it neither overflows for large x nor loses precision for small x
        if exponent > 0:
            weight = math.exp(-exponent) / (1.0 + math.exp(-exponent))
        else:
            weight = 1.0 / (1.0 + math.exp(exponent))
        return self.final_eps + (self.initial_eps - self.final_eps) * weight  # eq. (2)

    def __repr__(self) -> str:
        return f"SAGreedySchedule(initial_eps={self.initial_eps}, final_eps={self.final_eps}, beta={self.beta})"


def estimate_total_episodes(episodes_done: int, steps_done: int, total_steps: int) -> float:
    """
    Estimate ``N`` of eq. (2) from the timestep budget when it is not given:
    the episodes done so far plus the remaining steps divided by the mean steps per episode so far.
    Before the first episode ends, ``N`` is unknown and taken as infinite (so ``eps_n = eps_0``).

    :param episodes_done: episodes finished so far (``n``)
    :param steps_done: environment steps taken so far
    :param total_steps: the whole timestep budget of the run
    :return: the estimated total number of episodes
    """
    if episodes_done <= 0 or steps_done <= 0:
        return math.inf
    steps_per_episode = steps_done / episodes_done
    return episodes_done + max(total_steps - steps_done, 0) / steps_per_episode


def curriculum_stage(n_updates: int, switch_points: Sequence[int]) -> int:
    """
    The stage of the model's training curriculum (paper 2.1: 1-step, then 3-step, then 5-step predictions).

    :param n_updates: model gradient updates done so far
    :param switch_points: the update counts at which each next stage starts
    :return: the index of the current stage (0 for the first)
    """
    return sum(n_updates >= point for point in switch_points)


def next_planning_horizon(rollout_lengths: np.ndarray, horizon: int, max_horizon: int) -> int:
    """
    The adaptive planning horizon (the paper's future work): the next round's K from how deep this round's
    rollouts were accepted. At least half of them accepted through all K steps: look twice as deep (up to
    ``max_horizon``); else one step past the depth 90% of them did not exceed, so K follows the acceptance.

    :param rollout_lengths: accepted steps of each rollout of the round
    :param horizon: the round's K
    :param max_horizon: ``planning_horizon``, the bound
    :return: K for the next round, in ``[1, max_horizon]``
    """
    if len(rollout_lengths) == 0:
        return horizon
    if np.mean(rollout_lengths >= horizon) >= 0.5:
        return min(2 * horizon, max_horizon)
    depth = np.quantile(rollout_lengths, 0.9, method="inverted_cdf")  # the smallest depth 90% do not exceed
    return int(min(max(depth + 1, 1), max_horizon))


class ImaginedUpdates:
    """
    The extra Q-updates imagined transitions earn ("every 4 steps of real and model experience", paper): one per
    ``train_freq`` injected, run ``"spread"`` evenly over the real steps until the next planning round (each
    ``train()`` call takes its share, so no target network sees a burst) or ``"burst"``, all at the next ``train()``.
    Plain attributes, saved with the model.

    :param train_freq: imagined transitions per extra update (``imagined_train_freq``)
    :param schedule: ``"spread"`` or ``"burst"`` (``imagined_kwargs['update_schedule']``)
    :param planning_freq: real steps between planning rounds, over which ``"spread"`` pays off a round's updates
    """

    def __init__(self, train_freq: int, schedule: str, planning_freq: int) -> None:
        self.train_freq, self.schedule, self.planning_freq = train_freq, schedule, planning_freq
        self.reset()

    def reset(self) -> None:
        """Nothing owed (a fresh ``learn``)."""
        self.credit = 0  # imagined transitions injected and not yet turned into extra updates
        self.pending = 0  # extra updates owed and not yet run
        self.per_step = 0.0  # the spread schedule's rate, set by each planning round
        self.budget = 0.0  # its accumulated fractional share
        self.last_train_timestep = 0

    def owe(self, inserted: int) -> None:
        """Credit ``inserted`` imagined transitions: one extra update per ``train_freq`` of them."""
        self.credit += inserted
        owed = self.credit // self.train_freq
        self.credit -= owed * self.train_freq
        self.pending += owed
        # spread: what is owed now is paid off evenly over the real steps until the next planning round
        self.per_step = self.pending / self.planning_freq

    def take(self, num_timesteps: int) -> int:
        """The extra updates a ``train()`` call at ``num_timesteps`` runs."""
        elapsed = num_timesteps - self.last_train_timestep
        self.last_train_timestep = num_timesteps
        if self.schedule == "burst":
            extra = self.pending
        else:
            self.budget += self.per_step * elapsed
            extra = min(int(self.budget), self.pending)
            self.budget -= extra
        self.pending -= extra
        if self.pending == 0:
            self.budget = 0.0  # no share carried into the next round: it would arrive as a burst
        return extra

    @classmethod
    def from_legacy(cls, train_freq: int, schedule: str, planning_freq: int, saved: dict) -> "ImaginedUpdates":
        """The schedule of a model saved by 0.1, which kept its counters as private attributes of DynaDQN."""
        updates = cls(train_freq, schedule, planning_freq)
        updates.credit, updates.pending = saved.get("_imagined_credit", 0), saved.get("_pending_extra_updates", 0)
        updates.per_step, updates.budget = saved.get("_extra_updates_per_step", 0.0), saved.get("_extra_update_budget", 0.0)
        updates.last_train_timestep = saved.get("_last_train_timestep", 0)
        return updates
