"""
The benchmark methods, declared once: each grid method is a name, the zoo config whose entry for the game gives its
settings, the switches it sets over them, what it is and what it controls for. ``sample_efficiency.py`` and
``tune.py`` run them, ``aggregate.py`` reads their relations, ``docs/methods.md`` is generated from this file
(``python docs/generate.py``). Settings live in ``zoo_configs/``; a method only switches some of them.

Two switches are the benchmark's, not DynaDQN's (``BENCHMARK_SWITCHES``): they name a diagnostic planner class of
``benchmarks/diagnostic_planners.py`` and stay in the settings record so the tables can tell the runs apart.
"""

from dataclasses import dataclass, field
from typing import Any

# switches of the benchmark, not settings of DynaDQN: ``dyna_keywords`` turns them into a planner class
BENCHMARK_SWITCHES = ("inject_only", "replay_real_events")


@dataclass(frozen=True)
class Method:
    """
    One method of the grids.

    :param group: the section of ``docs/methods.md`` it is listed in
    :param about: what it is, in a sentence or two
    :param switches: the DynaDQN settings (and ``BENCHMARK_SWITCHES``) it sets over its config's entry
    :param config: the zoo config (``zoo_configs/``) whose entry for the game gives every other setting
    :param protocol: ``"paper"`` or ``"strong"``: which results folder its runs go to
    :param matches_updates_of: an update-matched control: no planning, as many Q-updates as that method's run on the
        same game and seed made (spread evenly), which must have finished first
    :param controls: what the method rules out or isolates, when it is a control or an ablation
    """

    group: str
    about: str
    switches: dict[str, Any] = field(default_factory=dict)
    config: str = "dyna_dqn.yml"
    protocol: str = "paper"
    matches_updates_of: str | None = None
    controls: str = ""


NO_PLANNING = {"planning_horizon": 0}
VALID_ONLY = {"ground_truth_acceptance": True, "use_validator": False}  # ground-truth acceptance, no validator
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
EMULATOR = {"planning_model": "emulator"}
EMULATOR_X4 = {**EMULATOR, **X4_BUDGET}

PAPER, PAPER_ABLATION = "The paper's protocol", "Ablations of the paper's protocol"
STRONG, CEILING = "The measuring stick (strong protocol)", "Controls and budget ablations of the ceiling"
SCREEN = "Screening ablations of dyna_validator_strong (50k steps)"
X4 = "The learned model at the ceiling's working point (dyna_emulator_x4's budget)"
ROWS = "Which of the ceiling's rows pay"
FINAL = "The final grid"
SAMPLED = "The sampling world model"


def strong(group: str, about: str, switches: dict | None = None, **kwargs: Any) -> Method:
    """A method of the strong protocol: the strong DQN's settings (``zoo_configs/dyna_dqn_strong.yml``)."""
    return Method(group, about, switches or {}, "dyna_dqn_strong.yml", "strong", **kwargs)


VALIDITY = {"ground_truth_draws": 64}  # ground truth is validity against 64 emulator draws with fresh random numbers


def sampled(about: str, switches: dict, **kwargs: Any) -> Method:
    """A method of the sampling world model: the strong protocol with ``zoo_configs/dyna_dqn_sampled.yml``."""
    return Method(SAMPLED, about, {**switches, "planner_kwargs": VALIDITY}, "dyna_dqn_sampled.yml", "strong", **kwargs)


SURE = {"min_cell_confidence": 0.99}  # the model vouches only for draws whose every cell is this sure (the *_sure methods)
FREEWAY_BUFFER = {"recent_buffer_kwargs": {"buffer_size": 40000}}  # the model trains on it; 10k steps are four Freeway episodes


# SpaceInvaders' timers on a trained agent's play: the step's phase in every period to 12 (the aliens shoot every 10
# frames), 40k recent steps and twice the updates (offline, 40k steps and 12,000 updates: 75.0% valid one step ahead
# against 66.8% at 10k and 6,000; with the phases 78.5%)
TIMERS = {
    "model_kwargs": {"time_periods": 12},
    "model_training_kwargs": {"gradient_steps": 50},
    "recent_buffer_kwargs": {"buffer_size": 40000},
}


def longer_history(frames: int, why: str) -> Method:
    """``dyna_sampled`` with the model reading ``frames`` frames of history instead of 4, for hidden timers."""
    return sampled(
        f"dyna_sampled with {frames} frames of history (model_kwargs history={frames}): {why}",
        {"ground_truth_metrics": True, "model_kwargs": {"history": frames}},
        controls="the history's length: hidden timers longer than the window",
    )


METHODS: dict[str, Method] = {
    # the paper's protocol: zoo_configs/dyna_dqn.yml
    "dqn_eps": Method(
        PAPER,
        "DQN with the paper's epsilon-greedy (constant epsilon = 0.3)",
        {**NO_PLANNING, "exploration_strategy": "linear", "exploration_initial_eps": 0.3, "exploration_final_eps": 0.3},
    ),
    "dqn_sa": Method(PAPER, "DQN with SA-greedy (eq. 2)", NO_PLANNING),
    "dqn_sa_updates": Method(
        PAPER,
        "DQN with SA-greedy and as many Q-updates as dyna_validator made, on real data only",
        NO_PLANNING,
        matches_updates_of="dyna_validator",
        controls="the extra Q-updates that imagined data brings",
    ),
    "rollout_dyna": Method(
        PAPER, "Rollout-Dyna-DQN (Holland et al. 2018): the validator off", {"use_validator": False}, controls="the validator"
    ),
    "dyna_validator": Method(PAPER, "Dyna-Validator as the paper describes it"),
    "dyna_validator_t05": Method(
        PAPER_ABLATION,
        "validator threshold T = 0.5 (the model-quality table shows T = 0.8 rejecting most exact predictions)",
        {"validator_threshold": 0.5},
    ),
    "dyna_validator_k50": Method(PAPER_ABLATION, "the paper's longer horizon K = 50", {"planning_horizon": 50}),
    "dyna_validator_k100": Method(PAPER_ABLATION, "the paper's longest horizon K = 100", {"planning_horizon": 100}),
    # the measuring stick: zoo_configs/dyna_dqn_strong.yml (MinAtar's reference DQN, data-efficient DQN on Atari)
    "dqn_strong": strong(STRONG, "the strong DQN, no planning", NO_PLANNING),
    "dqn_strong_updates": strong(
        STRONG,
        "the strong DQN with as many Q-updates as dyna_validator_strong made, on real data only",
        NO_PLANNING,
        matches_updates_of="dyna_validator_strong",
        controls="the extra Q-updates of dyna_validator_strong",
    ),
    "dyna_emulator": strong(
        STRONG,
        "the perfect-model ceiling: the same planner, rollouts taken by the real emulator",
        EMULATOR,
        controls="the model's errors: what planning buys with a perfect model",
    ),
    "dyna_truth": strong(
        STRONG,
        "the learned model, each frame accepted while it equals the emulator's (ground truth; no validator is trained)",
        VALID_ONLY,
        controls="the validator's mistakes",
    ),
    "dyna_validator_strong": strong(
        STRONG, "Dyna-Validator (learned model, learned validator), validator precision/recall logged", {"ground_truth_metrics": True}
    ),
    "dqn_strong_tuned": strong(
        CEILING,
        "the strong DQN with the best settings of its tuning study (results/tuning/Breakout__dqn_strong.md: lr 2.76e-4, "
        "target every 500, epsilon decayed over the first 10%); not adopted, since its fresh seeds split",
        {**NO_PLANNING, "learning_rate": 0.0002759390127064807, "target_update_interval": 500, "exploration_fraction": 0.1},
        controls="a baseline tuned with the method's budget",
    ),
    "dqn_strong_emulator_updates": strong(
        CEILING,
        "the strong DQN with as many Q-updates as dyna_emulator made, on real data only",
        NO_PLANNING,
        matches_updates_of="dyna_emulator",
        controls="the ceiling's extra Q-updates",
    ),
    "dqn_strong_emulator_x4_updates": strong(
        CEILING,
        "the strong DQN with as many Q-updates as dyna_emulator_x4 made, on real data only",
        NO_PLANNING,
        matches_updates_of="dyna_emulator_x4",
        controls="the x4 ceiling's extra Q-updates",
    ),
    "dyna_emulator_x4": strong(
        CEILING,
        "four times the ceiling's imagined transitions (planning every 250 real steps), the same extra Q-updates "
        "(one per 4 imagined transitions): more imagined data, not more compute",
        EMULATOR_X4,
    ),
    "dyna_emulator_u4": strong(
        CEILING, "four times the imagined transitions and four times the extra Q-updates", {**EMULATOR, "planning_freq": 250}
    ),
    "dyna_emulator_x4_k2": strong(
        CEILING,
        "the x4 ceiling's imagined volume in rollouts of at most 2 steps (500 per round), as short as the learned model's exact ones",
        {**EMULATOR, **SHALLOW_X4},
        controls="the rollouts' depth: does the gain need deep rollouts, or only the volume?",
    ),
    "dyna_emulator_x1_k2": strong(
        CEILING,
        "dyna_emulator_x4_k2's shape planning every 1,000 steps: a quarter of its imagined volume, about the exact "
        "rows dyna_truth_x4_transition_k2 kept",
        {**EMULATOR, **SHALLOW_X4, "planning_freq": 1000},
        controls="volume against which rows: do the learned model's exact rows buy less than as many emulator rows?",
    ),
    "dvs_termination": strong(
        SCREEN,
        "a termination head (imagined rows can end an episode) and rounded rewards",
        {"ground_truth_metrics": True, "model_predict_termination": True, "model_round_reward": True},
    ),
    "dvs_calibrated": strong(
        SCREEN,
        "the calibrated acceptance rule (10% of held-out real frames rejected) instead of T = 0.8",
        {"ground_truth_metrics": True, "validator_acceptance": "calibrated"},
    ),
    "dvs_mean_fake": strong(
        SCREEN,
        "eq. (6)'s fake term averaged over the batch, not over the wrong predictions",
        {"ground_truth_metrics": True, "validator_fake_term": "mean"},
    ),
    "dvs_apart": strong(
        SCREEN,
        "imagined transitions in a buffer of their own (10k), half of every Q-batch imagined",
        {"ground_truth_metrics": True, "imagined_buffer_size": 10_000, "imagined_batch_fraction": 0.5},
    ),
    "dvs_adaptive_k": strong(
        SCREEN, "the adaptive planning horizon, bounded by K = 10", {"ground_truth_metrics": True, "adaptive_horizon": True}
    ),
    "dvs_explore": strong(
        SCREEN,
        "rollouts explore: epsilon at least 0.3 inside planning, and a random first action",
        {"ground_truth_metrics": True, "planning_exploration_floor": 0.3, "planning_random_first_action": True},
    ),
    "dvs_x4": strong(X4, "Dyna-Validator (T = 0.8) at the x4 budget", DVS_X4),
    "dvs_x4_fixed": strong(X4, "dvs_x4 with the calibrated rule, a termination head and rounded rewards", DVS_X4_FIXED),
    "dvs_x4_rollout_d": strong(
        X4, "dvs_x4_fixed with D trained on 5-step rollouts in imagined contexts", {**DVS_X4_FIXED, "validator_horizon": 5}
    ),
    "dvs_x4_term02": strong(
        X4,
        "dvs_x4_fixed with the termination threshold at 0.2 (it missed half the real terminations at 0.5)",
        {**DVS_X4_FIXED, "model_termination_threshold": 0.2},
    ),
    "dvs_x4_termw": strong(
        X4,
        "dvs_x4_fixed with terminal transitions weighted 10x in the termination head's loss",
        {**DVS_X4_FIXED, "model_termination_weight": 10.0},
    ),
    "dvs_x4_sure": strong(
        X4,
        "dvs_x4_termw, rollouts stopped before a step whose reward or termination the model is unsure of (margin 0.2)",
        DVS_X4_SURE,
    ),
    "dvs_x4_sure_lr4": strong(
        X4,
        "dvs_x4_sure with the model's learning rate 1e-4 at every curriculum stage (paper: 1e-5 after the first; "
        "screened offline by benchmarks/model_depth.py)",
        DVS_X4_SURE_LR4,
    ),
    "dvs_x4_sure_lr4_k2": strong(
        X4, "dvs_x4_sure_lr4 in dyna_emulator_x4_k2's shape: 500 rollouts of at most 2 steps per round", DVS_X4_SURE_LR4_K2
    ),
    "dvs_x4_sure_lr4_k2_q50": strong(
        X4,
        "dvs_x4_sure_lr4_k2 with half of held-out real frames rejected by the calibrated rule (precision or volume?)",
        {**DVS_X4_SURE_LR4_K2, "validator_real_quantile": 0.5},
    ),
    "dvs_x4_sure_lr4_1step": strong(
        X4,
        "dvs_x4_sure_lr4 with the model trained on 1-step predictions only: offline it stayed exact deeper, and its "
        "updates cost a fifth of a 5-step one's",
        DVS_X4_SURE_LR4_1STEP,
    ),
    "dvs_x4_sure_lr4_1step_frames": strong(
        X4,
        "dvs_x4_sure_lr4_1step with the reward and termination read from the frames (model_outcome_head='frames')",
        {**DVS_X4_SURE_LR4_1STEP, "model_outcome_head": "frames"},
    ),
    "dvs_x4_sure_lr4_1step_g10": strong(
        X4,
        "dvs_x4_sure_lr4_1step with 10 model and 10 validator updates per round instead of 25: does the model need "
        "all of its training, most of DynaDQN's cost?",
        {**DVS_X4_SURE_LR4_1STEP, "model_gradient_steps": 10, "validator_gradient_steps": 10},
    ),
    "dvs_x4_sure_lr4_1step_half": strong(
        X4,
        "dvs_x4_sure_lr4_1step with half the model and validator updates (a round every 500 real steps) at twice "
        "their learning rates, the class defaults' schedule since (results/update_schedule.md)",
        {**DVS_X4_SURE_LR4_1STEP, "model_train_freq": 500, "model_learning_rate": 2e-4, "validator_learning_rate": 4e-4},
    ),
    "dvs_x4_sure_lr4_frames": strong(
        X4, "dvs_x4_sure_lr4 with the outcome read from the frames", {**DVS_X4_SURE_LR4, "model_outcome_head": "frames"}
    ),
    "dvs_x4_sure_lr4_k2_frames": strong(
        X4, "dvs_x4_sure_lr4_k2 with the outcome read from the frames", {**DVS_X4_SURE_LR4_K2, "model_outcome_head": "frames"}
    ),
    "dyna_truth_x4": strong(
        X4,
        "the learned model with ground-truth frame acceptance at the x4 budget (no validator)",
        {**VALID_ONLY, **X4_BUDGET},
        controls="the validator's mistakes at the x4 budget",
    ),
    "dyna_truth_x4_transition": strong(
        X4,
        "the learned model (termination head weighted 10x, rounded rewards), whole transitions accepted by ground "
        "truth: every injected row equals the real one",
        {
            "ground_truth_acceptance": "transition",
            "use_validator": False,
            "model_predict_termination": True,
            "model_round_reward": True,
            "model_termination_weight": 10.0,
            **X4_BUDGET,
        },
        controls="what exact learned-model rows can buy",
    ),
    "dyna_truth_x4_transition_k2": strong(
        X4,
        "dvs_x4_sure_lr4_k2's model and rollouts, whole transitions accepted by ground truth",
        TRUTH_X4_TRANSITION_K2,
        controls="what a perfect validator could buy in the 2-step shape",
    ),
    "dyna_truth_x4_transition_k2_m2000": strong(
        X4,
        "dyna_truth_x4_transition_k2 with 2,000 rollouts per round: about as many exact rows as dyna_emulator_x4_k2 "
        "injects, at about its Q-updates",
        {**TRUTH_X4_TRANSITION_K2, "n_rollouts": 2000},
    ),
    "dyna_truth_x4_transition_1step_frames": strong(
        X4,
        "dvs_x4_sure_lr4_1step_frames's model (K = 10), every injected row checked against the emulator",
        {**TRUTH_TRANSITION_SURE_LR4, **X4_BUDGET, **ONE_STEP_MODEL, "model_outcome_head": "frames"},
    ),
    "dyna_truth_x4_transition_k2_frames": strong(
        X4,
        "dyna_truth_x4_transition_k2 with the outcome read from the frames",
        {**TRUTH_X4_TRANSITION_K2, "model_outcome_head": "frames"},
    ),
    "dyna_emulator_x4_k2_rfa": strong(
        X4,
        "dyna_emulator_x4_k2 with a uniformly random first action in every rollout: a rollout that starts with the "
        "agent's own action repeats a real row the buffer holds",
        {**EMULATOR, **SHALLOW_X4, **COUNTERFACTUAL},
    ),
    "dvs_x4_sure_lr4_k2_rfa": strong(
        X4, "dvs_x4_sure_lr4_k2 with a random first action in every rollout", {**DVS_X4_SURE_LR4_K2, **COUNTERFACTUAL}
    ),
    "dyna_truth_x4_transition_k2_rfa": strong(
        X4,
        "dyna_truth_x4_transition_k2 with a random first action in every rollout",
        {**TRUTH_X4_TRANSITION_K2, **COUNTERFACTUAL},
    ),
    "dyna_emulator_x4_quiet": strong(
        ROWS,
        "dyna_emulator_x4 with only the rows that neither score nor end an episode injected (what a model right only "
        "where nothing happens would give)",
        {**EMULATOR_X4, "inject_only": "quiet"},
        controls="the ceiling's rewards and terminations",
    ),
    "dyna_emulator_x4_events": strong(
        ROWS, "the converse: only the rows that score or end an episode", {**EMULATOR_X4, "inject_only": "events"}
    ),
    "dyna_emulator_x4_event_rollouts": strong(
        ROWS,
        "only the rollouts that score or end an episode somewhere, each one whole: the paths that lead to the events",
        {**EMULATOR_X4, "inject_only": "event_rollouts"},
    ),
    "dqn_strong_replay_events": strong(
        ROWS,
        "no imagination: each round 125 real rows that scored or ended an episode (about what dyna_emulator_x4_events "
        "injects on SpaceInvaders) copied again from the recent buffer",
        {**EMULATOR_X4, "replay_real_events": 125},
        controls="new eventful experience against more weight on the eventful rows replay already holds",
    ),
    # the final grid: zoo_configs/dyna_dqn_tuned.yml holds the tuned settings
    "dyna_validator_tuned": Method(
        FINAL,
        "Dyna-Validator as tuned with the strong DQN's budget (results/tuning/Breakout__dvs_x4_sure_lr4_1step.md): "
        "dvs_x4_sure_lr4_1step with K = 5, the calibrated rule's quantile 0.186, planning every 250 steps",
        {"ground_truth_metrics": True},
        config="dyna_dqn_tuned.yml",
        protocol="strong",
    ),
    "dqn_strong_validator_tuned_updates": strong(
        FINAL,
        "the strong DQN with as many Q-updates as dyna_validator_tuned made, on real data only",
        NO_PLANNING,
        matches_updates_of="dyna_validator_tuned",
        controls="the tuned method's extra Q-updates",
    ),
    # the sampling world model (issue "a world model that samples"): zoo_configs/dyna_dqn_sampled.yml, the x4 budget;
    # ground truth is validity, against 64 draws of the emulator with fresh random numbers
    "dyna_sampled": sampled(
        "Dyna-Validator with the sampling world model (SampledWorldModel: the last 4 frames, the previous action, the "
        "episode step; one of 32 outcomes drawn), the validator's calibrated rule; validity logged",
        {"ground_truth_metrics": True},
    ),
    "dyna_sampled_truth": sampled(
        "the sampling model, each imagined step accepted while it is valid (one of 64 emulator draws); no validator",
        VALID_ONLY,
        controls="the validator's mistakes on sampled steps: what valid sampled rows can buy",
    ),
    "dyna_sampled_truth_k10": sampled(
        "dyna_sampled_truth with rollouts up to 10 steps, the ceiling's own depth (planning_horizon=10; the sampling "
        "model's config uses 5)",
        {**VALID_ONLY, "planning_horizon": 10},
        controls="the rollouts' depth: the ceiling's gain on SpaceInvaders needs 10-step rollouts (2-step ones at 4x "
        "the rollouts gain little)",
    ),
    "dyna_sampled_truth_x5": sampled(
        "dyna_sampled_truth with five times the rollouts (n_rollouts=500): rollouts stop at the first invalid step, so "
        "at 100 they inject about 77k rows on SpaceInvaders against the ceiling's 376k; at 500 about as many",
        {**VALID_ONLY, "n_rollouts": 500},
        controls="the volume of valid rows: do the model's valid rows pay at the ceiling's count?",
    ),
    "dyna_sampled_truth_x2": sampled(
        "dyna_sampled_truth with twice the rollouts (n_rollouts=200): about as many rows as dyna_sampled_sure_x5 passed "
        "on SpaceInvaders (163k), all of them valid",
        {**VALID_ONLY, "n_rollouts": 200},
        controls="volume against precision: do valid rows at the volume both judges pass pay, where those judges' "
        "rows (some of them invalid) did not?",
    ),
    "dyna_sampled_sure": sampled(
        "dyna_sampled with the model vouching only for draws whose every cell is at least 0.99 sure (model_kwargs "
        "min_cell_confidence=0.99), beside the validator's D > T: on eight online models' own play the least sure cell "
        "ranks draws better than D (ROC AUC 0.77-0.88 against 0.72-0.81), and beside D > T it keeps 29-69% of the "
        "draws at 80-95% exact (D alone: 71-90% at 59-89%)",
        {"ground_truth_metrics": True, "model_kwargs": {**SURE}},
        controls="the model's own doubt as a second judge: fewer rows, more of them valid",
    ),
    "dyna_sampled_sure_x5": sampled(
        "dyna_sampled_sure with five times the rollouts (n_rollouts=500), validity not logged (the 64-draw judge would "
        "dominate the cost): with the model's doubt beside D the rows were 85-89% valid but a third as many, and valid "
        "rows at the ceiling's volume (dyna_sampled_truth_x5) recovered 80% of its gain on SpaceInvaders seed 0",
        {"n_rollouts": 500, "model_kwargs": {**SURE}},
        controls="the volume of rows both judges pass, without the emulator",
    ),
    "dyna_sampled_sure_x15": sampled(
        "dyna_sampled_sure with fifteen times the rollouts (n_rollouts=1500), validity not logged (as "
        "dyna_sampled_sure_x5): at 500 both judges passed 163k rows on SpaceInvaders, a third of the ceiling's "
        "volume, at which valid rows (dyna_sampled_truth_x5) paid on seeds 0-1; three times the starts pass about as many",
        {"n_rollouts": 1500, "model_kwargs": {**SURE}},
        controls="the volume of rows both judges pass, at the count where valid rows paid, without the emulator",
    ),
    "dyna_sampled_sure_x5_timers": sampled(
        "dyna_sampled_sure_x5 with the model reading the episode step's phase in every period 3 to 12 (model_kwargs "
        "time_periods=12), a recent buffer of 40,000 steps and 50 model updates every 500 real steps: valid-only rows "
        "matched the emulator's 2-step rollouts, so the lever is valid depth; offline on a trained agent's SpaceInvaders "
        "play (40k steps, 12,000 updates) the phases lifted one-step validity from 75.0% to 78.5% and five-step validity "
        "from 14.3% to 24.7%",
        {"n_rollouts": 500, **TIMERS, "model_kwargs": {**SURE, "time_periods": 12}},
        controls="the model's valid depth on the agent's own play: timers, data, updates",
    ),
    "dyna_sampled_truth_timers": sampled(
        "dyna_sampled_truth with dyna_sampled_sure_x5_timers' model (model_kwargs time_periods=12, a recent buffer of "
        "40,000 steps, 50 model updates every 500 real steps): each rollout stops at its first invalid step, so its rows "
        "per rollout are the model's valid depth online (dyna_sampled_truth: 74k rows from 100 rollouts a round)",
        {**VALID_ONLY, **TIMERS},
        controls="the valid depth of the timers' model online, at the sampling config's budget",
    ),
    "dyna_sampled_all": sampled(
        "the sampling model, every imagined step accepted (no validator); validity logged",
        {"use_validator": False, "ground_truth_metrics": True},
        controls="the validator: does it beat accepting everything?",
    ),
    "dyna_sampled_h8": longer_history(
        8,
        "Freeway's cars move every 2 to 6 frames on countdowns one frame does not show, and a window of 4 frames misses "
        "the last move of the slow ones",
    ),
    "dyna_sampled_h8_r40k": sampled(
        "dyna_sampled_h8 with a recent buffer of 40,000 real steps (recent_buffer_kwargs buffer_size=40000): the model "
        "trains on the recent buffer, and 10,000 steps are four Freeway episodes; offline, 40k steps of the agent's play "
        "lift the 8-frame model from 62.9% to 77.3% valid one step ahead",
        {"ground_truth_metrics": True, "model_kwargs": {"history": 8}, **FREEWAY_BUFFER},
        controls="the model's data: how many recent real steps it trains on (planning starts are drawn from them too)",
    ),
    "dyna_sampled_h8_r40k_sure": sampled(
        "dyna_sampled_h8_r40k with the model's doubt beside the validator (model_kwargs min_cell_confidence=0.99)",
        {"ground_truth_metrics": True, "model_kwargs": {"history": 8, **SURE}, **FREEWAY_BUFFER},
        controls="the model's own doubt on Freeway, where 36% of the rows D passes are invalid",
    ),
    "dyna_sampled_h8_r40k_sure_x5": sampled(
        "dyna_sampled_h8_r40k_sure with five times the rollouts (n_rollouts=500), validity not logged: with both judges "
        "Freeway's rows were 94% valid, but only 26k of them (seed 0)",
        {"n_rollouts": 500, "model_kwargs": {"history": 8, **SURE}, **FREEWAY_BUFFER},
        controls="the volume of the rows both judges pass on Freeway",
    ),
    "dyna_sampled_h8_r40k_keep": sampled(
        "dyna_sampled_h8_r40k drawing its unsure cells from the newest frame (model_kwargs keep_unsure=0.03): the modes "
        "of a Freeway score's redrawn trails (each about 1/10 likely) leave every trail off, a frame the game never shows",
        {"ground_truth_metrics": True, "model_kwargs": {"history": 8, "keep_unsure": 0.03}, **FREEWAY_BUFFER},
        controls="how the drawn outcome's unsure cells are decoded",
    ),
    "dyna_sampled_one_cell": sampled(
        "dyna_sampled drawing each channel that holds one cell in every real frame (the player) as its likeliest cell "
        "(model_kwargs one_cell=True): the modes of a hedged player keep none of its cells, and the outcome heads read "
        "a frame without a player as a reward or an end (two online Asterix models on 6,000 steps of their own agent's "
        "play: 184 and 298 rewards drawn where the game gives 52 and 48, 253 and 292 ends against 58 and 61; with one "
        "cell 73 and 110 rewards, 114 and 104 ends)",
        {"ground_truth_metrics": True, "model_kwargs": {"one_cell": True}},
        controls="how the drawn outcome's player is decoded",
    ),
    "dyna_sampled_one_cell_heads128": sampled(
        "dyna_sampled_one_cell with the outcome heads also learning on 128 one-step windows of their own in each model "
        "update (model_training_kwargs outcome_batch_size=128): given the real frames, the one-cell model's heads called "
        "a reward at 65 of 66 Asterix episode ends; fresh heads on its agent's play called 304 rewards, 28 at ends, after "
        "3,000 updates of 32 rows, 52 and 12 after 1,500 of 128",
        {"ground_truth_metrics": True, "model_kwargs": {"one_cell": True}, "model_training_kwargs": {"outcome_batch_size": 128}},
        controls="the outcome heads' batch: rare events one or two to a batch of 32",
    ),
    "dyna_sampled_heads128": sampled(
        "dyna_sampled with the outcome heads also learning on 128 one-step windows of their own in each model update "
        "(model_training_kwargs outcome_batch_size=128), without one_cell: on Asterix the heads on 32-row batches took "
        "an enemy's collision for a gold's, and 128 rows of their own fixed that (dyna_sampled_one_cell_heads128); "
        "the other games' heads train on the same 32-row batches",
        {"ground_truth_metrics": True, "model_training_kwargs": {"outcome_batch_size": 128}},
        controls="the outcome heads' batch, without the one-cell draw",
    ),
    "dyna_sampled_h12": longer_history(12, "SpaceInvaders' alien move and shot timers run up to 12 and 10 frames"),
    "dyna_sampled_g50": sampled(
        "dyna_sampled with twice the model's updates (model_training_kwargs gradient_steps=50 every 500 real steps): "
        "at 25 the model sees each recent transition about 0.8 times before the buffer turns over",
        {"ground_truth_metrics": True, "model_training_kwargs": {"gradient_steps": 50}},
        controls="the model's training budget online",
    ),
    "dyna_sampled_frame_prior": sampled(
        "dyna_sampled with the prior also reading each outcome's frame (model_kwargs frame_prior=32: a conv net scores "
        "every outcome's drawn frame beside the newest frame and the action)",
        {"ground_truth_metrics": True, "model_kwargs": {"frame_prior": 32}},
        controls="the prior's reading of the outcome frames: collisions learned in outcomes the prior did not pick",
    ),
    "dyna_sampled_event_first": sampled(
        "dyna_sampled with each step's event drawn first (model_kwargs event_first=True: the reward and termination from "
        "a head on the trunk, at their calibrated probabilities; the frame given the event)",
        {"ground_truth_metrics": True, "model_kwargs": {"event_first": True, "calibrated_outcomes": True}},
        controls="where a rare event's frame and reward come from: drawn from the inputs first, or read off a drawn frame",
    ),
    "dyna_sampled_head_reset": sampled(
        "dyna_sampled with its outcome heads re-initialised every 500 model updates (10k real steps: the recent buffer "
        "turned over) and retrained alone for 2,000 updates on the recent buffer (model_training_kwargs "
        "outcome_reset_interval=500, outcome_reset_updates=2000)",
        {"ground_truth_metrics": True, "model_training_kwargs": {"outcome_reset_interval": 500, "outcome_reset_updates": 2000}},
        controls="the outcome heads' primacy: heads stuck on the first, random play's rewards",
    ),
    "dqn_strong_sampled_updates": strong(
        SAMPLED,
        "the strong DQN with as many Q-updates as dyna_sampled made, on real data only",
        NO_PLANNING,
        matches_updates_of="dyna_sampled",
        controls="the sampling model's extra Q-updates",
    ),
}
# protocol -> (default methods, result folder per suite); the first method of a list is the one the update-matched
# control of that list reads, so it runs first
PROTOCOLS = {
    "paper": (
        ["dyna_validator", "dqn_eps", "dqn_sa", "rollout_dyna", "dqn_sa_updates"],
        {"minatar": "sample_efficiency", "atari": "atari100k"},
    ),
    "strong": (
        ["dyna_validator_strong", "dqn_strong", "dyna_emulator", "dyna_truth", "dqn_strong_updates"],
        {"minatar": "strong_minatar", "atari": "strong_atari100k"},
    ),
}
# update-matched control -> the planning method whose Q-update count it matches
UPDATE_MATCHED = {name: m.matches_updates_of for name, m in METHODS.items() if m.matches_updates_of}


def switch_text(switches: dict[str, Any]) -> str:
    return ", ".join(f"`{key}={value!r}`" for key, value in switches.items()) or "none"


def methods_markdown() -> str:
    """``docs/methods.md``: every method by group, with its config, switches and what it controls for."""
    lines = [
        "# Benchmark methods",
        "",
        "<!-- generated from benchmarks/methods.py by `python docs/generate.py`; edit that file, not this page -->",
        "",
        "Each method of the grids is one `DynaDQN` configuration: the entry of its zoo config for the game",
        "(`sb3_dyna/zoo_configs/`), then its switches. Run any of them with",
        "`python benchmarks/sample_efficiency.py --methods NAME ...`; the defaults of `--protocol paper` are",
        f"{', '.join(f'`{m}`' for m in PROTOCOLS['paper'][0])}, of `--protocol strong`",
        f"{', '.join(f'`{m}`' for m in PROTOCOLS['strong'][0])}.",
        "An update-matched control plans nothing and makes as many Q-updates as the method it names made on the same",
        "game and seed, spread evenly over the run.",
    ]
    for group in dict.fromkeys(m.group for m in METHODS.values()):
        lines += ["", f"## {group}", "", "| method | config | switches | what it is | controls for |", "|---|---|---|---|---|"]
        for name, m in METHODS.items():
            if m.group == group:
                controls = m.controls or (f"matches the Q-updates of `{m.matches_updates_of}`" if m.matches_updates_of else "")
                lines.append(f"| `{name}` | `{m.config}` | {switch_text(m.switches)} | {m.about} | {controls} |")
    return "\n".join(lines) + "\n"
