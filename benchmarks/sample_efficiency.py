"""
Sample efficiency grid (issue: evidence, section 1): the paper's methods under identical settings, on MinAtar
(CPU scale) or on Atari with the paper's 100k-step protocol (`--suite atari`).

Methods (one class, switches only):
  dqn_eps          DQN, the paper's epsilon-greedy (constant eps = 0.3)
  dqn_sa           DQN, SA-greedy (eq. 2)
  dqn_sa_updates   DQN, SA-greedy, as many Q-updates as dyna_validator made on the same game and seed (real data only)
  rollout_dyna     Rollout-Dyna-DQN (validator off)
  dyna_validator   Dyna-Validator

Ablations, one setting of Dyna-Validator changed (not in the default grid: ask for them with --methods):
  dyna_validator_t05   validator threshold T = 0.5 (the model-quality threshold table shows T = 0.8 rejecting
                       most exact predictions)
  dyna_validator_k50   the paper's longer horizons: K = 50
  dyna_validator_k100  K = 100

The strong protocol (`--protocol strong`, issue "the measuring stick"): every method at the strong DQN's settings
(zoo_configs/dyna_dqn_strong.yml: MinAtar's reference DQN, or data-efficient DQN on Atari), results in strong_minatar/
(strong_atari100k/):
  dqn_strong             the strong DQN (no planning)
  dqn_strong_updates     the strong DQN with as many Q-updates as dyna_validator_strong made (real data only)
  dyna_emulator          the perfect-model ceiling: the same planner, rollouts taken by the real emulator
  dyna_truth             the learned model, each frame accepted while it equals the emulator's (ground truth;
                         no validator is trained)
  dyna_validator_strong  Dyna-Validator (learned model, learned validator), validator precision/recall logged
  dyna_validator_tuned   Dyna-Validator tuned with the strong DQN's budget (results/tuning/Breakout__dvs_x4_sure_lr4_1step.md):
                         dvs_x4_sure_lr4_1step with K = 5, the calibrated rule's quantile 0.186, planning every 250 steps
  dqn_strong_validator_tuned_updates  the strong DQN with as many Q-updates as dyna_validator_tuned made (real data
                         only): the final grid's update-matched control
Controls and budget ablations of the ceiling (not in the default list):
  dqn_strong_tuned       the strong DQN with the best settings of its tuning study (results/tuning/Breakout__dqn_strong.md:
                         lr 2.76e-4, target every 500, epsilon decayed over the first 10%); not adopted, since its fresh
                         seeds split; run beside dqn_strong on every game to settle which baseline is the stronger
  dqn_strong_emulator_updates  the strong DQN with as many Q-updates as dyna_emulator made (real data only)
  dqn_strong_emulator_x4_updates  the same against dyna_emulator_x4 (its control where dyna_emulator was not run)
  dyna_emulator_x4       four times the imagined transitions (planning every 250 real steps), the same extra
                         Q-updates (one per 4 imagined transitions): more imagined data, not more compute
  dyna_emulator_u4       four times the imagined transitions and four times the extra Q-updates
  dyna_emulator_x1_k2    dyna_emulator_x4_k2's 2-step, 500-rollout shape planning every 1,000 steps: a quarter of its
                         imagined volume, about the exact rows dyna_truth_x4_transition_k2 kept (92-100k) at its
                         Q-update count; do the learned model's exact rows buy less than as many rows of the emulator?
Screening ablations of dyna_validator_strong (issue "make imagined experience pay"), one change each, precision/recall
logged; screened at 50k steps beside dqn_strong and dyna_validator_strong at the same budget (epsilon anneals over the
budget, so 100k runs are no reference), in a folder of their own:
    python benchmarks/sample_efficiency.py --protocol strong --steps 50000 --games Breakout Freeway --seeds 0 1 \
        --methods dqn_strong dyna_validator_strong dvs_termination dvs_calibrated dvs_mean_fake dvs_explore dvs_apart dvs_adaptive_k --out benchmarks/results/screen_50k
  dvs_termination        a termination head (imagined rows can end an episode) and rounded rewards
  dvs_calibrated         the calibrated acceptance rule (10% of held-out real frames rejected) instead of T = 0.8
  dvs_mean_fake          eq. (6)'s fake term averaged over the batch, not over the wrong predictions
  dvs_explore            rollouts explore: epsilon at least 0.3 inside planning, and a random first action
  dvs_apart              imagined transitions in a buffer of their own (10k), half of every Q-batch imagined
  dvs_adaptive_k         the adaptive planning horizon, bounded by K = 10
The learned model at the ceiling's working point (dyna_emulator_x4's budget: planning every 250 steps, one extra
Q-update per 4 imagined transitions), at 100k steps beside the measuring stick's runs:
  dvs_x4                 Dyna-Validator (T = 0.8) at that budget
  dvs_x4_fixed           and the calibrated rule, a termination head and rounded rewards
  dvs_x4_rollout_d       dvs_x4_fixed with D trained on 5-step rollouts in imagined contexts (validator_horizon=5)
  dvs_x4_term02          dvs_x4_fixed with the termination threshold at 0.2
  dvs_x4_termw           dvs_x4_fixed with terminal transitions weighted 10x in the termination head's loss
  dvs_x4_sure            dvs_x4_termw, rollouts stopped before a step whose reward or termination the model is unsure of
                         (model_outcome_margin=0.2)
  dvs_x4_sure_lr4        dvs_x4_sure with the model's learning rate 1e-4 at every curriculum stage (paper: 1e-5 after the first)
  dyna_truth_x4          the learned model with ground-truth acceptance at that budget (no validator)
  dyna_truth_x4_transition  the learned model (termination head weighted 10x, rounded rewards) with ground-truth
                         acceptance of the whole transition: every injected row equals the real one
  dvs_x4_sure_lr4_k2     dvs_x4_sure_lr4 in dyna_emulator_x4_k2's shape: 500 rollouts of at most 2 steps per round
  dvs_x4_sure_lr4_k2_q50 that with half of held-out real frames rejected by the calibrated rule (validator_real_quantile=0.5)
  dyna_truth_x4_transition_k2  dvs_x4_sure_lr4_k2's model and rollouts, whole transitions accepted by ground truth
  dyna_truth_x4_transition_k2_m2000  that with 2,000 rollouts per round instead of 500: about as many exact rows as
                         dyna_emulator_x4_k2 injects (395k) at about its Q-updates; planning is cheap beside model training
  dvs_x4_sure_lr4_1step  dvs_x4_sure_lr4 with the model trained on 1-step predictions only (model_curriculum=(1,))
  dvs_x4_sure_lr4_1step_frames  that with model_outcome_head="frames"
  dvs_x4_sure_lr4_1step_g10  dvs_x4_sure_lr4_1step with 10 model and 10 validator updates per round instead of 25:
                         model training is most of DynaDQN's cost; does the model need all of it?
  dyna_truth_x4_transition_1step_frames  its model (K = 10), every injected row checked against the emulator
  *_frames               dvs_x4_sure_lr4 (K = 10), dvs_x4_sure_lr4_k2 and dyna_truth_x4_transition_k2 with the reward and
                         termination read from the transition's frames (model_outcome_head="frames"): the bottleneck
                         head almost never gives a +1
  dyna_emulator_x4_quiet dyna_emulator_x4 with only the rows that neither score nor end an episode injected: do
                         the ceiling's rewards and terminations carry its gain, or its quiet rows?
  dyna_emulator_x4_events  the converse: only the rows that score or end an episode
  dyna_emulator_x4_event_rollouts  only the rollouts that score or end an episode somewhere, each one whole
  dqn_strong_replay_events  its control: no imagination; each round 125 real rows that scored or ended an episode
                         (about what dyna_emulator_x4_events injects on SpaceInvaders) copied again from the recent buffer
  *_rfa                  dyna_emulator_x4_k2, dvs_x4_sure_lr4_k2 and dyna_truth_x4_transition_k2 with a uniformly random
                         first action in every rollout (planning_random_first_action): a rollout that starts with the
                         action the agent took from that state repeats a real row the buffer holds

Settings of the paper protocol come from the game's entry of zoo_configs/dyna_dqn.yml (`minatar` or `atari` anchors; the Atari one
uses data-efficient settings: learning starts 1.6k, target update 2k, train_freq 4). Every run writes its own JSON result
(config, seed, evaluation curve, machine) as it goes; rerunning skips finished runs, so the grid can be
completed over several sittings. Every --checkpoint-every real steps (default: at each evaluation) a run is
checkpointed (model, replay and recent buffers, in the git-ignored checkpoints/ of the results folder); a run cut off
goes on from its last checkpoint when the grid is started again, on fresh environment episodes, and its result file lists each resumption (`resumed`). A run that was
never cut off is the same as before. Runs can be split over processes with --shard I/N.

    python benchmarks/sample_efficiency.py                   # full grid: 5 games x 5 methods x 3 seeds x 100k steps
    python benchmarks/sample_efficiency.py --quick           # minutes: Breakout, 1 seed, 5k steps
    python benchmarks/sample_efficiency.py --protocol strong # the measuring stick: 5 games x 5 methods x 3 seeds
    python benchmarks/aggregate.py                           # tables, curves, rliable aggregates
    python benchmarks/sample_efficiency.py --suite atari --games Pong --methods dqn_sa dyna_validator --seeds 0
                                                             # Atari-100k (400k frames), results in atari100k/
    python benchmarks/sample_efficiency.py --suite atari --methods dqn_sa rollout_dyna dyna_validator \
        dyna_validator_k50 dyna_validator_k100 --seeds 0 1 2 3 4   # the paper's protocol: 4 games, K = 10/50/100
"""

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time
from fractions import Fraction
from pathlib import Path

import numpy as np
import torch as th
import yaml
from machine import commit, describe_machine
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_dyna import DynaDQN, make_atari_vec_env, make_minatar_env
from sb3_dyna.envs import MINATAR_MAX_EPISODE_STEPS
from sb3_dyna.planner import ImaginedTransitions, Planner
from sb3_dyna.settings import grouped
from sb3_dyna.zoo import ZOO_KEYS

ROOT = Path(__file__).resolve().parent.parent
SUITES = {  # suite -> (games, environment id, policy, environment maker)
    "minatar": (["Breakout", "Freeway", "Asterix", "SpaceInvaders", "Seaquest"], "MinAtar/{}-v1", "MinAtarPolicy", make_minatar_env),
    "atari": (["Pong", "SpaceInvaders", "MsPacman", "Qbert"], "{}NoFrameskip-v4", "CnnPolicy", make_atari_vec_env),
}
# protocol -> (zoo config, default methods, result folder per suite); the first method of a list is the one the
# update-matched control of that list reads, so it runs first
PROTOCOLS = {
    "paper": (
        "dyna_dqn.yml",
        ["dyna_validator", "dqn_eps", "dqn_sa", "rollout_dyna", "dqn_sa_updates"],
        {"minatar": "sample_efficiency", "atari": "atari100k"},
    ),
    "strong": (
        "dyna_dqn_strong.yml",
        ["dyna_validator_strong", "dqn_strong", "dyna_emulator", "dyna_truth", "dqn_strong_updates"],
        {"minatar": "strong_minatar", "atari": "strong_atari100k"},
    ),
}
# update-matched control -> the planning method whose Q-update count it matches
UPDATE_MATCHED = {
    "dqn_sa_updates": "dyna_validator",
    "dqn_strong_updates": "dyna_validator_strong",
    "dqn_strong_emulator_updates": "dyna_emulator",
    "dqn_strong_emulator_x4_updates": "dyna_emulator_x4",
    "dqn_strong_validator_tuned_updates": "dyna_validator_tuned",
}
X4_BUDGET = {"planning_freq": 250, "imagined_train_freq": 4}  # dyna_emulator_x4's: 4x the imagined data, same updates
DVS_X4 = {"ground_truth_metrics": True, **X4_BUDGET}
DVS_X4_FIXED = {**DVS_X4, "validator_acceptance": "calibrated", "model_predict_termination": True, "model_round_reward": True}
DVS_X4_SURE = {**DVS_X4_FIXED, "model_termination_weight": 10.0, "model_outcome_margin": 0.2}
SHALLOW_X4 = {**X4_BUDGET, "planning_horizon": 2, "n_rollouts": 500}  # the x4 imagined volume in 2-step rollouts
COUNTERFACTUAL = {"planning_random_first_action": True}
ONE_STEP_MODEL = {"model_curriculum": [1], "model_curriculum_switch": [], "model_batch_size": 32}
DVS_X4_SURE_LR4 = {**DVS_X4_SURE, "model_learning_rate": 1e-4}
DVS_X4_SURE_LR4_1STEP = {**DVS_X4_SURE_LR4, **ONE_STEP_MODEL}  # that model trained on 1-step predictions only
DVS_X4_SURE_LR4_K2 = {**DVS_X4_SURE_LR4, **SHALLOW_X4}
# dvs_x4_sure_lr4's model with every injected row checked against the emulator (frame, reward, termination)
TRUTH_TRANSITION_SURE_LR4 = {
    "ground_truth_acceptance": "transition",
    "use_validator": False,
    "model_predict_termination": True,
    "model_round_reward": True,
    "model_termination_weight": 10.0,
    "model_outcome_margin": 0.2,
    "model_learning_rate": 1e-4,
}
TRUTH_X4_TRANSITION_K2 = {**TRUTH_TRANSITION_SURE_LR4, **SHALLOW_X4}
STRONG_SWITCHES = {
    "dqn_strong": {"planning_horizon": 0},
    "dqn_strong_updates": {"planning_horizon": 0},
    "dqn_strong_emulator_updates": {"planning_horizon": 0},
    "dqn_strong_emulator_x4_updates": {"planning_horizon": 0},
    "dqn_strong_validator_tuned_updates": {"planning_horizon": 0},
    "dqn_strong_tuned": {
        "planning_horizon": 0,
        "learning_rate": 0.0002759390127064807,
        "target_update_interval": 500,
        "exploration_fraction": 0.1,
    },
    "dyna_emulator": {"planning_model": "emulator"},
    "dyna_truth": {"ground_truth_acceptance": True, "use_validator": False},  # no validator to train: it decides nothing
    "dyna_validator_strong": {"ground_truth_metrics": True},
    "dyna_emulator_x4": {"planning_model": "emulator", **X4_BUDGET},
    "dyna_emulator_u4": {"planning_model": "emulator", "planning_freq": 250},
    # the ceiling's imagined volume in rollouts as short as the learned model's exact ones (about 2 steps): does
    # the gain need deep rollouts, or only the volume?
    "dyna_emulator_x4_k2": {"planning_model": "emulator", **SHALLOW_X4},
    # that shape at a quarter of the volume, as many rows as the learned model got right in it: volume or which rows?
    "dyna_emulator_x1_k2": {"planning_model": "emulator", **SHALLOW_X4, "planning_freq": 1000},
    "dvs_termination": {"ground_truth_metrics": True, "model_predict_termination": True, "model_round_reward": True},
    "dvs_calibrated": {"ground_truth_metrics": True, "validator_acceptance": "calibrated"},
    "dvs_mean_fake": {"ground_truth_metrics": True, "validator_fake_term": "mean"},
    "dvs_apart": {"ground_truth_metrics": True, "imagined_buffer_size": 10_000, "imagined_batch_fraction": 0.5},
    "dvs_adaptive_k": {"ground_truth_metrics": True, "adaptive_horizon": True},
    "dvs_explore": {"ground_truth_metrics": True, "planning_exploration_floor": 0.3, "planning_random_first_action": True},
    # the ceiling's working point (dyna_emulator_x4: 4x the planning rounds, the same Q-updates) with the learned
    # model, alone (dvs_x4), with the validator and model fixes of issue 14 together (dvs_x4_fixed), and that with
    # one more change: D trained on 5-step rollouts in imagined contexts, the termination head's threshold at 0.2
    # (it missed half the real terminations at 0.5), terminal transitions weighted 10x in its loss
    "dvs_x4": {**DVS_X4},
    "dvs_x4_fixed": {**DVS_X4_FIXED},
    "dvs_x4_rollout_d": {**DVS_X4_FIXED, "validator_horizon": 5},
    "dvs_x4_term02": {**DVS_X4_FIXED, "model_termination_threshold": 0.2},
    "dvs_x4_termw": {**DVS_X4_FIXED, "model_termination_weight": 10.0},
    "dyna_truth_x4": {"ground_truth_acceptance": True, "use_validator": False, **X4_BUDGET},
    "dvs_x4_sure": {**DVS_X4_SURE},
    # the model's later curriculum stages at the first stage's learning rate (screened offline: benchmarks/model_depth.py)
    "dvs_x4_sure_lr4": {**DVS_X4_SURE_LR4},
    # that in dyna_emulator_x4_k2's shape: 500 rollouts of at most 2 steps per round, where the model is most often right
    "dvs_x4_sure_lr4_k2": {**DVS_X4_SURE_LR4_K2},
    # that with a stricter calibrated rule (half of held-out real frames rejected, not a tenth): precision or volume?
    "dvs_x4_sure_lr4_k2_q50": {**DVS_X4_SURE_LR4_K2, "validator_real_quantile": 0.5},
    # every injected row equal to the real one (frame, reward, termination): what learned-model rows can buy
    "dyna_truth_x4_transition": {
        "ground_truth_acceptance": "transition",
        "use_validator": False,
        "model_predict_termination": True,
        "model_round_reward": True,
        "model_termination_weight": 10.0,
        **X4_BUDGET,
    },
    # dvs_x4_sure_lr4_k2's model and rollouts with a perfect validator of whole transitions: what D could buy there
    "dyna_truth_x4_transition_k2": {**TRUTH_X4_TRANSITION_K2},
    # four times the rollouts: as many exact learned-model rows as the ceiling's emulator rows, the same extra updates
    "dyna_truth_x4_transition_k2_m2000": {**TRUTH_X4_TRANSITION_K2, "n_rollouts": 2000},
    # the model trained on 1-step predictions only (no 3- and 5-step stages): offline it stayed exact deeper
    # (model_depth_Breakout.md, model_depth_SpaceInvaders.md), and its updates cost a fifth of a 5-step one's
    "dvs_x4_sure_lr4_1step": {**DVS_X4_SURE_LR4_1STEP},
    # that with the reward and termination read from the frames: its rows held no reward on SpaceInvaders
    "dvs_x4_sure_lr4_1step_frames": {**DVS_X4_SURE_LR4_1STEP, "model_outcome_head": "frames"},
    # Dyna-Validator as tuned (results/tuning/Breakout__dvs_x4_sure_lr4_1step.md: 8 trials, the DQN study's budget;
    # adopted, since the best trial beat the method's own settings on both fresh seeds): the settings of the final grid
    "dyna_validator_tuned": {
        **DVS_X4_SURE_LR4_1STEP,
        "planning_horizon": 5,
        "validator_real_quantile": 0.1858095438689481,
        "planning_freq": 250,
    },
    # that with 40% of the model and validator updates: at the defaults they cost more than all of DQN
    "dvs_x4_sure_lr4_1step_g10": {**DVS_X4_SURE_LR4_1STEP, "model_gradient_steps": 10, "validator_gradient_steps": 10},
    # that with half the model and validator updates (a round every 500 real steps, not 250) at twice their learning
    # rates, the class defaults' schedule since (offline: results/update_schedule.md)
    "dvs_x4_sure_lr4_1step_half": {
        **DVS_X4_SURE_LR4_1STEP,
        "model_train_freq": 500,
        "model_learning_rate": 2e-4,
        "validator_learning_rate": 4e-4,
    },
    # and its model and rollouts with every injected row checked against the emulator: exact learned rows that score
    "dyna_truth_x4_transition_1step_frames": {**TRUTH_TRANSITION_SURE_LR4, **X4_BUDGET, **ONE_STEP_MODEL, "model_outcome_head": "frames"},
    # the outcome read from the frames, so that a right frame comes with its reward
    "dvs_x4_sure_lr4_frames": {**DVS_X4_SURE_LR4, "model_outcome_head": "frames"},
    "dvs_x4_sure_lr4_k2_frames": {**DVS_X4_SURE_LR4_K2, "model_outcome_head": "frames"},
    "dyna_truth_x4_transition_k2_frames": {**TRUTH_X4_TRANSITION_K2, "model_outcome_head": "frames"},
    # the three rungs of the 2-step shape, each rollout's first action a counterfactual of the one the agent took
    "dyna_emulator_x4_k2_rfa": {"planning_model": "emulator", **SHALLOW_X4, **COUNTERFACTUAL},
    "dvs_x4_sure_lr4_k2_rfa": {**DVS_X4_SURE_LR4_K2, **COUNTERFACTUAL},
    "dyna_truth_x4_transition_k2_rfa": {**TRUTH_X4_TRANSITION_K2, **COUNTERFACTUAL},
    # which of the ceiling's rows carry its gain: only the emulator rows that neither score nor end an episode
    # (what a model right only where nothing happens would give), at about the same volume
    "dyna_emulator_x4_quiet": {"planning_model": "emulator", **X4_BUDGET, "inject_only": "quiet"},
    # and the converse: only the rows that score or end an episode (about an eighth of them on SpaceInvaders)
    "dyna_emulator_x4_events": {"planning_model": "emulator", **X4_BUDGET, "inject_only": "events"},
    # whole rollouts, but only those that score or end somewhere: the paths that lead to the events
    "dyna_emulator_x4_event_rollouts": {"planning_model": "emulator", **X4_BUDGET, "inject_only": "event_rollouts"},
    # its control: as many real scoring or ending rows per round copied again from the recent buffer
    "dqn_strong_replay_events": {"planning_model": "emulator", **X4_BUDGET, "replay_real_events": 125},
}
# switches of the benchmark, not settings of DynaDQN (taken out before the model is built)
BENCHMARK_SWITCHES = ("inject_only", "replay_real_events")
SWITCHES = {
    "dqn_eps": {"planning_horizon": 0, "exploration_strategy": "linear", "exploration_initial_eps": 0.3, "exploration_final_eps": 0.3},
    "dqn_sa": {"planning_horizon": 0},
    "dqn_sa_updates": {"planning_horizon": 0},
    "rollout_dyna": {"use_validator": False},
    "dyna_validator": {},
    "dyna_validator_t05": {"validator_threshold": 0.5},
    "dyna_validator_k50": {"planning_horizon": 50},
    "dyna_validator_k100": {"planning_horizon": 100},
    **STRONG_SWITCHES,
}


def protocol_of(method: str) -> str:
    return "strong" if method in STRONG_SWITCHES else "paper"


def base_settings(env_id: str, protocol: str) -> dict:
    entry = yaml.safe_load((ROOT / "zoo_configs" / PROTOCOLS[protocol][0]).read_text())[env_id]
    return {k: v for k, v in entry.items() if k not in ZOO_KEYS}


def method_settings(env_id: str, method: str) -> dict:
    """A method's DynaDQN settings on an env: its protocol's YAML entry, then the method's switches."""
    return {**base_settings(env_id, protocol_of(method)), **SWITCHES[method]}


def filter_rows(imagined: ImaginedTransitions, rows: str) -> ImaginedTransitions:
    """
    Keep only some of a planning round's imagined rows.

    :param rows: ``"quiet"``: those with reward 0 that do not end the episode; ``"events"``: the others;
        ``"event_rollouts"``: every row of the rollouts that hold at least one of the others
    """
    quiet = (imagined.rewards == 0) & ~imagined.dones.astype(bool)
    keep = {"quiet": quiet, "events": ~quiet, "event_rollouts": np.isin(imagined.rollouts, imagined.rollouts[~quiet])}[rows]
    kept = {name: getattr(imagined, name)[keep] for name in ("obs", "next_obs", "actions", "rewards", "dones", "rollouts", "scores")}
    return dataclasses.replace(imagined, **kept)


class RowFilterPlanner(Planner):
    """
    A diagnostic planner (``planner_class``): planning keeps only some of its imagined rows (``filter_rows``). Being
    the planner's class, it survives the planner's re-creation after a divergence, as a patched method would not.

    :param rows: which rows to keep (``filter_rows``)
    """

    def __init__(self, *args, rows: str, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.rows = rows

    def rollout(self, *args, **kwargs) -> ImaginedTransitions:
        return filter_rows(super().rollout(*args, **kwargs), self.rows)


def dyna_keywords(settings: dict) -> dict:
    """A method's DynaDQN keywords: its settings grouped, the benchmark-only ``inject_only`` as its planner class."""
    keywords = grouped({name: value for name, value in settings.items() if name not in BENCHMARK_SWITCHES})
    if "inject_only" in settings:
        keywords["planner_class"] = RowFilterPlanner
        keywords["planner_kwargs"] = {**(keywords.get("planner_kwargs") or {}), "rows": settings["inject_only"]}
    return keywords


def replay_real_events(model: DynaDQN, per_round: int) -> None:
    """
    A control for the events-only ceiling: each planning round, instead of imagining, copies ``per_round`` real rows
    that scored or ended an episode, drawn with replacement from the recent buffer, into the imagined store (the same
    extra Q-updates follow). Is the ceiling's gain new eventful experience, or more weight on the eventful rows
    replay already holds?
    """
    recent = model.recent_buffer

    def real_events(start_obs, *args, **kwargs):
        rows, envs = np.nonzero((recent.steps >= 0) & ((recent.rewards != 0) | recent.terminations))
        pick = model._dyna_rng.integers(0, len(rows), per_round if len(rows) else 0)
        rows, envs = rows[pick], envs[pick]
        obs = recent.obs[rows, envs]
        next_obs = recent.spec.shift(th.as_tensor(obs), th.as_tensor(recent.next_frames[rows, envs])).numpy()
        m = len(start_obs)
        return ImaginedTransitions(
            obs=obs,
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

    model.planner.rollout = real_events


def finite_or_none(totals: dict) -> dict:
    """NaN (a ratio with nothing to count) as JSON null."""
    return {key: None if isinstance(value, float) and value != value else value for key, value in totals.items()}


def write_atomic(path: Path, data: dict) -> None:
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(data, indent=1))
    os.replace(temporary, path)


RESUME_SEED_OFFSET = 100_000  # a resumed run's environments: seed + this x the resumption's number (evaluation: 10,000 + that)
CHECKPOINT_SLOTS = ("a", "b")  # a checkpoint is written into the slot the result file does not name, then named


def save_checkpoint(model: DynaDQN, folder: Path) -> None:
    """What a run needs to go on: the model (networks, optimisers, counters, generators), the replay buffer (imagined
    rows included) and, with planning, the recent real-state buffer (emulator snapshots included)."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "replay.pkl")
    if model.planning_enabled:
        model.save_recent_buffer(folder / "recent.pkl")
    (folder / "complete").touch()  # last: a slot without it was cut off while being written


def load_checkpoint(folder: Path, env, seed: int) -> DynaDQN:
    """The model of ``save_checkpoint`` on a fresh ``env``, its generators reseeded with ``seed``."""
    model = DynaDQN.load(folder / "model.zip", env=env)
    model.load_replay_buffer(folder / "replay.pkl")
    if model.planning_enabled:
        model.load_recent_buffer(folder / "recent.pkl")
    model.set_random_seed(seed)
    return model


class Evaluate(BaseCallback):
    """
    Greedy evaluation every `every` real steps; the result file is rewritten after each. With a checkpoint folder,
    the run is checkpointed every `checkpoint_every` real steps (``save_checkpoint``, at the next rollout's start) and
    the result file names the checkpoint: a run cut off (a session's end, a crash) goes on from there when the grid is
    started again.
    """

    def __init__(self, env, every, episodes, record, path, checkpoints: Path | None = None, checkpoint_every: int | None = None):
        super().__init__()
        self.env, self.every, self.episodes, self.record, self.path, self.checkpoints = env, every, episodes, record, path, checkpoints
        self.checkpoint_every = checkpoint_every or every
        done = (record.get("checkpoint") or {}).get("step", 0)  # a resumed run: where its checkpoint left it
        self.next_at = (done // every + 1) * every
        self.next_checkpoint_at = (done // self.checkpoint_every + 1) * self.checkpoint_every
        self.checkpoint_due = False

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_at:
            self.next_at += self.every
            returns, _ = evaluate_policy(
                self.model, self.env, n_eval_episodes=self.episodes, deterministic=True, return_episode_rewards=True
            )
            point = {
                "step": self.num_timesteps,
                "mean": float(np.mean(returns)),
                "returns": [float(r) for r in returns],
                "q_updates": int(self.model._n_updates),
                "imagined": int(getattr(self.model, "n_imagined", 0)),
                "wall_s": round(time.time() - self.record["started"], 1),
            }
            if self.model.planning_enabled and self.model.ground_truth_metrics:
                point["validator_truth"] = finite_or_none(
                    self.model.diagnostics.validator_truth_totals
                )  # precision/recall so far, vs the emulator
            self.record["curve"].append(point)
            write_atomic(self.path, self.record)
            print(f"  {self.path.stem} step {self.num_timesteps}: return {np.mean(returns):.2f}", flush=True)
        if self.checkpoints is not None and self.num_timesteps >= self.next_checkpoint_at:
            self.next_checkpoint_at += self.checkpoint_every
            self.checkpoint_due = True
        return True

    def _on_rollout_start(self) -> None:
        # here, not at the evaluation: SB3 stores a step's transition after the callbacks of that step, and trains after
        # the rollout; at the next rollout's start every step so far is stored and trained on
        if not self.checkpoint_due:
            return
        self.checkpoint_due = False
        previous = (self.record.get("checkpoint") or {}).get("slot")
        slot = CHECKPOINT_SLOTS[1] if previous == CHECKPOINT_SLOTS[0] else CHECKPOINT_SLOTS[0]
        began = time.time()
        save_checkpoint(self.model, self.checkpoints / slot)
        # the wall clock of the curve includes the saves; their share is kept apart, to subtract where it matters
        self.record["checkpoint_s"] = round(self.record.get("checkpoint_s", 0.0) + time.time() - began, 1)
        self.record["checkpoint"] = {"slot": slot, "step": self.num_timesteps, "wall_s": round(time.time() - self.record["started"], 1)}
        write_atomic(self.path, self.record)


def result_path(folder: Path, game: str, method: str, seed: int) -> Path:
    """Where a run's result file lives: one file per game, method and seed (the tables read it by this name)."""
    return folder / f"{game}__{method}__s{seed}.json"


def run(game, method, seed, args) -> None:
    protocol = protocol_of(method)
    out = Path(args.out or ROOT / "benchmarks" / "results" / (PROTOCOLS[protocol][2][args.suite] + ("_quick" if args.quick else "")))
    out.mkdir(parents=True, exist_ok=True)
    path = result_path(out, game, method, seed)
    previous = json.loads(path.read_text()) if path.exists() else None
    if previous and previous.get("finished"):
        return
    _, env_pattern, policy, make_env = SUITES[args.suite]
    env_id = env_pattern.format(game)
    settings = method_settings(env_id, method)
    if method in UPDATE_MATCHED:
        reference = result_path(out, game, UPDATE_MATCHED[method], seed)
        if not reference.exists() or not json.loads(reference.read_text()).get("finished"):
            print(f"skip {path.stem}: needs {reference.name} first", flush=True)
            return
        # the same number of updates, spread evenly: gradient_steps / train_freq = updates per real step
        target_updates = json.loads(reference.read_text())["q_updates"]
        per_step = Fraction(target_updates / max(args.steps - settings["learning_starts"], 1)).limit_denominator(16)
        settings["gradient_steps"], settings["train_freq"] = max(per_step.numerator, 1), per_step.denominator
    checkpoints = out / "checkpoints" / path.stem
    # a run cut off goes on from its last checkpoint, if it ran with the same settings and budget
    resume = (previous or {}).get("checkpoint")
    if resume and not (
        previous["settings"] == json.loads(json.dumps(settings))
        and previous["steps"] == args.steps
        and (checkpoints / resume["slot"] / "complete").exists()
    ):
        print(f"  {path.stem}: its checkpoint is of other settings or gone; starting again", flush=True)
        resume = None
    if resume:
        record = previous
        # each resumption: where, on which machine and commit; the wall clock counts the time that trained, not the gap
        record.setdefault("resumed", []).append(
            {"step": resume["step"], "machine": describe_machine(), "commit": commit(), "command": " ".join(["python", *sys.argv])}
        )
        record["curve"] = [point for point in record["curve"] if point["step"] <= resume["step"]]
        record["started"] = time.time() - resume["wall_s"]
        print(f"resume {path.stem} at step {resume['step']}", flush=True)
    else:
        shutil.rmtree(checkpoints, ignore_errors=True)  # another run's, or a run's of other settings
        record = {
            "suite": args.suite,
            "protocol": protocol,
            "env_id": env_id,
            "game": game,
            "method": method,
            "seed": seed,
            "steps": args.steps,
            "settings": settings,
            "machine": describe_machine(),
            "command": " ".join(["python", *sys.argv]),
            "commit": commit(),
            "started": time.time(),
            "curve": [],
            "finished": False,
        }
        print(f"run {path.stem}", flush=True)
    # The grid's protocol since its first run: training episodes as MinAtar defines them (no time limit), and
    # evaluation episodes cut at make_minatar_env's default limit, without which a greedy Seaquest agent resting
    # at the surface never ends an episode. Capping training too would need the whole grid rerun.
    train_kwargs = {"max_episode_steps": None} if args.suite == "minatar" else {}
    record["eval_max_episode_steps"] = MINATAR_MAX_EPISODE_STEPS if args.suite == "minatar" else None
    # fresh episodes after a resumption: the environments restart (SB3 resets them in learn()), on seeds of their own
    offset = RESUME_SEED_OFFSET * len(record.get("resumed", []))
    if resume:
        model = load_checkpoint(checkpoints / resume["slot"], make_env(env_id, seed=seed + offset, **train_kwargs), seed + offset)
    else:
        model = DynaDQN(policy, make_env(env_id, seed=seed, **train_kwargs), seed=seed, **dyna_keywords(settings))
    if "replay_real_events" in settings:
        replay_real_events(model, settings["replay_real_events"])
    evaluation = Evaluate(
        make_env(env_id, seed=10_000 + seed + offset), args.eval_every, args.eval_episodes, record, path, checkpoints, args.checkpoint_every
    )
    model.learn(args.steps - model.num_timesteps, callback=evaluation, reset_num_timesteps=not resume)
    record.update(
        finished=True,
        wall_s=round(time.time() - record["started"], 1),
        q_updates=int(model._n_updates),
        imagined=int(getattr(model, "n_imagined", 0)),
        model_updates=int(getattr(model, "n_model_updates", 0)),
    )
    if model.planning_enabled and model.ground_truth_metrics:
        record["validator_truth"] = finite_or_none(model.diagnostics.validator_truth_totals)
    if model.planning_enabled:
        repeats = model.diagnostics.first_action_repeat_fraction
        record["first_action_repeat_fraction"] = None if repeats != repeats else repeats  # NaN: it never planned
        record["row_events"] = finite_or_none(model.diagnostics.row_event_fractions)
    if model.planning_enabled and model.needs_emulator:
        record["snapshot_bytes_per_recent_transition"] = model.recent_buffer.snapshot_bytes() / max(len(model.recent_buffer), 1)
    # kept (git-ignored) so that pictures and model-quality checks of a grid agent need no retraining
    model_path = out / "models" / f"{path.stem}.zip"
    model.save(model_path)
    record["model_file"] = str(model_path.relative_to(out))
    record.pop("checkpoint", None)
    write_atomic(path, record)
    shutil.rmtree(checkpoints, ignore_errors=True)  # the run is done: its checkpoints are of no further use


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", choices=sorted(SUITES), default="minatar")
    parser.add_argument("--games", nargs="+", default=None, help="default: every game of the suite")
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="paper", help="the default methods (see above)")
    parser.add_argument("--methods", nargs="+", default=None, choices=sorted(SWITCHES), metavar="METHOD", help="see above")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--checkpoint-every", type=int, default=None, help="real steps between checkpoints (default: --eval-every)")
    parser.add_argument("--shard", default="0/1", help="I/N: run every N-th job starting at I")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    games = SUITES[args.suite][0]
    if args.quick:
        args.games, args.seeds, args.steps, args.eval_every, args.eval_episodes = games[:1], [0], 5000, 2500, 3
    args.games = args.games or games
    args.methods = args.methods or PROTOCOLS[args.protocol][1]
    unknown = sorted(set(args.games) - set(games))
    if unknown:
        parser.error(f"--games {' '.join(unknown)}: not in the {args.suite} suite; choose from {', '.join(games)}")
    th.set_num_threads(args.threads)
    index, count = (int(x) for x in args.shard.split("/"))
    jobs = [(g, m, s) for s in args.seeds for g in args.games for m in args.methods]
    for number, job in enumerate(jobs):
        if number % count == index:
            print(f"[{number + 1}/{len(jobs)}]", end=" ", flush=True)
            run(*job, args)


if __name__ == "__main__":
    main()
