"""
Planners that answer a question of the benchmarks, passed to DynaDQN by class (``planner_class``) so they survive
the planner's re-creation after a divergence, as a patched method would not. ``dyna_keywords`` picks them from the
benchmark switches ``inject_only`` and ``replay_real_events`` (``methods.BENCHMARK_SWITCHES``).
"""

import dataclasses

import numpy as np
import torch as th
from methods import BENCHMARK_SWITCHES

from sb3_dyna.planner import ImaginedTransitions, Planner
from sb3_dyna.settings import grouped

ROW_FIELDS = ("obs", "next_obs", "actions", "rewards", "dones", "rollouts", "scores")


def filter_rows(imagined: ImaginedTransitions, rows: str) -> ImaginedTransitions:
    """
    Keep only some of a planning round's imagined rows.

    :param rows: ``"quiet"``: those with reward 0 that do not end the episode; ``"events"``: the others;
        ``"event_rollouts"``: every row of the rollouts that hold at least one of the others
    """
    quiet = (imagined.rewards == 0) & ~imagined.dones.astype(bool)
    keep = {"quiet": quiet, "events": ~quiet, "event_rollouts": np.isin(imagined.rollouts, imagined.rollouts[~quiet])}[rows]
    return dataclasses.replace(imagined, **{name: getattr(imagined, name)[keep] for name in ROW_FIELDS})


class RowFilterPlanner(Planner):
    """
    Planning keeps only some of its imagined rows (``filter_rows``): which of the ceiling's rows carry its gain?

    :param rows: which rows to keep (``filter_rows``)
    """

    def __init__(self, *args, rows: str, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.rows = rows

    def rollout(self, *args, **kwargs) -> ImaginedTransitions:
        return filter_rows(super().rollout(*args, **kwargs), self.rows)


class ReplayRealEventsPlanner(Planner):
    """
    A control for the events-only ceiling: each planning round, instead of imagining, copies ``per_round`` real rows
    that scored or ended an episode, drawn with replacement from the recent buffer, into the imagined store (the same
    extra Q-updates follow). Is the ceiling's gain new eventful experience, or more weight on the eventful rows
    replay already holds?

    :param per_round: real eventful rows copied per planning round
    """

    def __init__(self, *args, per_round: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.per_round = per_round

    def rollout(self, obs, reward_history, previous_actions, exploration_rate, rng, snapshots=None, context=None) -> ImaginedTransitions:
        recent = self.recent_buffer
        assert recent is not None, "DynaDQN sets the planner's recent buffer"
        rows, envs = np.nonzero((recent.steps >= 0) & ((recent.rewards != 0) | recent.terminations))
        pick = rng.integers(0, len(rows), self.per_round if len(rows) else 0)
        rows, envs = rows[pick], envs[pick]
        starts = recent.obs[rows, envs]
        next_obs = recent.spec.shift(th.as_tensor(starts), th.as_tensor(recent.next_frames[rows, envs])).numpy()
        m = len(obs)
        return ImaginedTransitions(
            obs=starts,
            next_obs=next_obs,
            actions=recent.actions[rows, envs],
            rewards=recent.rewards[rows, envs],
            dones=recent.terminations[rows, envs],
            rollouts=np.arange(len(rows)) % m,
            rollout_lengths=np.zeros(m),
            scores=np.ones(len(rows)),
            model_steps=len(rows),
            horizon=1,
            first_actions=np.full(m, -1),
        )


def dyna_keywords(settings: dict) -> dict:
    """A method's DynaDQN keywords: its settings grouped, a benchmark switch as its planner class and kwargs."""
    keywords = grouped({name: value for name, value in settings.items() if name not in BENCHMARK_SWITCHES})
    for switch, planner_class, keyword in (
        ("inject_only", RowFilterPlanner, "rows"),
        ("replay_real_events", ReplayRealEventsPlanner, "per_round"),
    ):
        if switch in settings:
            keywords["planner_class"] = planner_class
            keywords["planner_kwargs"] = {**(keywords.get("planner_kwargs") or {}), keyword: settings[switch]}
    return keywords
