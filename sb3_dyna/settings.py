"""
Every setting DynaDQN adds to DQN, declared once: its default, its documentation and its check.

The method switches stay flat keyword arguments of ``DynaDQN`` (``SWITCHES``: they are what rl_zoo3's Optuna
sampler returns, and rl_zoo3 merges sampled values shallowly). Everything else is grouped the SB3 way, one
``*_kwargs`` dictionary per component (``GROUPS``), as ``policy_kwargs`` and ``replay_buffer_kwargs`` are:

==========================  ===========================  ==================================================
keyword                     declaration                  what it configures
==========================  ===========================  ==================================================
``model_kwargs``            ``ModelSettings``            the environment model G (``model_class``'s arguments)
``model_training_kwargs``   ``ModelTrainingSettings``    when and how G is trained (eq. 4, its curriculum)
``validator_training_kwargs`` ``ValidatorTrainingSettings`` how the validator D is trained (eq. 6) and calibrated
``planner_kwargs``          ``PlannerSettings``          how rollouts choose actions
``imagined_kwargs``         ``ImaginedSettings``         where imagined rows are stored and when they are replayed
``recent_buffer_kwargs``    ``RecentBufferSettings``     the recent real transitions planning starts from
==========================  ===========================  ==================================================

The constructor's docstring, the docs' settings page (``python docs/generate.py``) and the YAML check of
``sb3_dyna.zoo`` are all made from these declarations. The flat names of earlier releases (``model_train_freq``,
``sticky_action_prob``, ...) still work, with a ``DeprecationWarning`` naming the new place (``LEGACY_NAMES``).
"""

import dataclasses
import functools
import math
import textwrap
import warnings
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any

import numpy as np

from sb3_dyna.env_model import MODEL_ARCHS
from sb3_dyna.validator import VALIDATOR_FAKE_TERMS

# A check returns None when a value is fine, else what it must be ("must be an integer >= 1")
Check = Callable[[Any], str | None]


def setting(default: Any, doc: str, check: Check, legacy: str | None = None) -> Any:
    """
    Declare one setting: a dataclass field carrying its documentation and its check.

    :param default: the default value
    :param doc: the documentation, as in an SB3 ``:param:`` line
    :param check: the value check
    :param legacy: the flat keyword name of earlier releases (grouped settings only)
    """
    return dataclasses.field(default=default, metadata={"doc": doc, "check": check, "legacy": legacy})


# --- value checks ---------------------------------------------------------------------------------------
def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) and math.isfinite(value)


def integer(low: int, example: str = "") -> Check:
    return lambda v: None if _is_int(v) and v >= low else f"must be an integer >= {low}{example}"


def number(low: float | None = None, high: float | None = None, closed: str = "", example: str = "") -> Check:
    """A finite number in an interval; ``closed`` names the closed ends ("low", "high", "both")."""
    low_ok = (lambda v: v >= low) if closed in ("low", "both") else (lambda v: v > low)  # type: ignore[operator]
    high_ok = (lambda v: v <= high) if closed in ("high", "both") else (lambda v: v < high)  # type: ignore[operator]
    if high is None:
        text = f"must be a number {'>=' if closed in ('low', 'both') else '>'} {low:g}{example}"
    else:
        text = (
            f"must be in {'[' if closed in ('low', 'both') else '('}{low:g}, {high:g}{']' if closed in ('high', 'both') else ')'}{example}"
        )
    return lambda v: None if _is_number(v) and (low is None or low_ok(v)) and (high is None or high_ok(v)) else text


def boolean(value: Any) -> str | None:
    return None if isinstance(value, (bool, np.bool_)) else "must be True or False"


def one_of(*choices: Any, why: str = "") -> Check:
    text = why or f"is unknown: use one of {choices}"
    return lambda v: None if isinstance(v, str) and v in choices else text


def optional(check: Check, text: str) -> Check:
    """None or a value that passes ``check``; ``text`` says both."""
    return lambda v: None if v is None or check(v) is None else text


def integers(low: int, text: str) -> Check:
    """A non-empty sequence of integers >= low."""
    return lambda v: None if _is_sequence(v) and len(v) >= 1 and all(_is_int(x) and x >= low for x in v) else text


def _is_sequence(value: Any) -> bool:
    return isinstance(value, Sequence) and not isinstance(value, str)


def per_stage(element: Check, text: str) -> Check:
    """One value for all curriculum stages or one per stage (the count is checked against the curriculum later)."""
    return lambda v: (
        None if all(element(x) is None for x in (v if _is_sequence(v) else [v])) and (not _is_sequence(v) or len(v) >= 1) else text
    )


def emulator_class_check(value: Any) -> str | None:
    from sb3_dyna.emulator import Emulator

    ok = value is None or (isinstance(value, type) and issubclass(value, Emulator))
    return None if ok else "must be a subclass of sb3_dyna.emulator.Emulator (or None)"


def ground_truth_check(value: Any) -> str | None:
    ok = isinstance(value, (bool, np.bool_)) or value in ("frame", "transition")
    return None if ok else "must be False, 'frame' (True) or 'transition'"


# --- the flat switches ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Switches:
    """The method switches: flat keyword arguments of ``DynaDQN``, what the paper's methods and Optuna's trials differ by."""

    planning_horizon: int = setting(
        10, "K, the maximal length of an imagined rollout; 0 disables planning (plain DQN)", integer(0, " (0 disables planning)")
    )
    adaptive_horizon: bool = setting(
        False,
        "choose K per planning round from how deep the previous round's rollouts were accepted "
        "(``sb3_dyna.schedules.next_planning_horizon``), bounded by ``planning_horizon``, logged as ``dyna/planning_horizon``. "
        "It needs an acceptance rule (the validator or ground truth): without one every rollout runs to the bound",
        boolean,
    )
    n_rollouts: int = setting(100, "m, the number of start states of one planning round (paper: 100)", integer(1))
    planning_freq: int = setting(1000, "plan every ``planning_freq`` real steps once the model has been trained", integer(1))
    planning_model: str = setting(
        "learned",
        'what takes the imagined steps: ``"learned"`` (the environment model, the method) or ``"emulator"`` (the real '
        "environment restored to each start state: the perfect-model ceiling; no model or validator is trained; planning "
        "starts at ``model_training_kwargs['learning_starts']`` either way, so every rung plans on the same schedule). The "
        "emulator keeps a snapshot per recent transition (MinAtar: about 6.7 KB, Atari 14.5 KB)",
        one_of("learned", "emulator"),
    )
    emulator_class: type | None = setting(
        None,
        "the ``sb3_dyna.emulator.Emulator`` subclass that restores and steps ``env``; None picks the one that fits "
        "(MinAtar, or ALE Atari behind ``AtariWrapper``, in a ``DummyVecEnv``)",
        emulator_class_check,
    )
    ground_truth_acceptance: bool | str = setting(
        False,
        "with the learned model, accept each predicted frame while it (and every earlier one of its rollout) equals the "
        'emulator\'s, instead of asking the validator: a perfect validator. ``True`` (or ``"frame"``) judges frames, as '
        'the validator does; ``"transition"`` also rejects a step whose reward does not round to the true clipped reward '
        "or whose termination differs from the emulator's (what no frame validator sees)",
        ground_truth_check,
    )
    ground_truth_metrics: bool = setting(
        False,
        "step the emulator beside the learned model and log the validator's precision and recall against it "
        "(``dyna/validator_precision``, ``dyna/validator_recall``) and the errors of the injected transitions "
        "(``dyna/imagined_exact_fraction``, ``dyna/imagined_reward_error``)",
        boolean,
    )
    use_validator: bool = setting(True, "stop rollouts at the first frame the validator rejects (False: Rollout-Dyna-DQN)", boolean)
    validator_threshold: float = setting(
        0.8,
        "T: a predicted frame is accepted when D's probability is greater than T (paper: 0.8)",
        number(0.0, 1.0, example=" (paper: 0.8)"),
    )
    validator_acceptance: str = setting(
        "auto",
        '``"threshold"`` accepts above the fixed T (the paper); ``"calibrated"`` sets the threshold after each validator '
        "round so that ``1 - validator_training_kwargs['real_quantile']`` of held-out real frames pass (every 10th real step is kept "
        "out of D's training for this), logged as ``dyna/validator_threshold`` with the held-out acceptance "
        '``dyna/validator_heldout_real_acc``; ``"auto"``: the paper\'s fixed T for image observations, calibrated for vector '
        "and Discrete ones (where a D that scores continuous predictions rarely reaches 0.8 for real frames either: on "
        "Acrobot-v1 after 5,000 steps, no real frame did)",
        one_of("auto", "threshold", "calibrated"),
    )
    imagined_train_freq: int | None = setting(
        4,
        'one extra Q-learning gradient step per ``imagined_train_freq`` imagined transitions injected ("every 4 steps of '
        'real and model experience", paper); None: Q-updates follow real steps only',
        optional(integer(1), "must be None or an integer >= 1"),
    )
    frame_loss_clip: float = setting(
        15.0,
        "C of the clipped frame loss ``max(loss, C)``, per pixel on the 0..255 scale (paper: 15); also the tolerance of a "
        "pixel frame that counts as equal to the emulator's",
        number(0.0, closed="low", example=" (paper: 15)"),
    )
    exploration_strategy: str = setting(
        "sa_greedy", '``"sa_greedy"`` (eq. 2) or ``"linear"`` (SB3\'s linear epsilon schedule)', one_of("sa_greedy", "linear")
    )
    sa_beta: float = setting(0.5, "beta, the scale factor of eq. 2 (paper: 0.5)", number(0.0, example=" (paper: 0.5)"))
    sa_total_episodes: int | None = setting(
        None,
        "N of eq. 2; None estimates it from the timestep budget (see ``estimate_total_episodes``)",
        optional(integer(1), "must be None or an integer >= 1"),
    )


# --- the grouped settings -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ModelSettings:
    """``model_kwargs``: the keyword arguments of the default ``model_class``, ``sb3_dyna.env_model.EnvironmentModel``."""

    arch: str = setting(
        "auto",
        'the preset: ``"auto"`` (by observation space), ``"oh2015"`` (the paper\'s model, a GPU setting), ``"nature"`` '
        '(light Atari-sized model), ``"small"`` (MinAtar-sized images) or ``"mlp"`` (vector and Discrete observations)',
        one_of("auto", *MODEL_ARCHS, why=f"is unknown: use 'auto' or one of {sorted(MODEL_ARCHS)}"),
        legacy="model_arch",
    )
    predict_delta: bool = setting(
        True,
        "pixel and vector models output the change to the last frame (an untrained model then copies the last frame); "
        "False predicts the frame itself, as Oh et al. 2015",
        boolean,
        legacy="model_predict_delta",
    )
    predict_termination: bool | None = setting(
        None,
        "a termination head, trained on real terminations (time-limit truncations are not terminations); an imagined step "
        "it predicts terminal enters the replay buffer with ``done=True`` and ends its rollout. False: imagined rows never "
        "end an episode (the paper's model). None: by observation, True for state vectors (without it half of the imagined "
        "CartPole rows ran past the pole's fall: 42% valid at 20k steps), False for images (the paper's)",
        optional(boolean, "must be True, False or None (by observation: True for vectors, False for images)"),
        legacy="model_predict_termination",
    )
    round_reward: bool = setting(
        False,
        "round imagined rewards to -1, 0 or 1, the values clipped real rewards take; False keeps the regression's output "
        "clipped to [-1, 1] (the paper's reward head)",
        boolean,
        legacy="model_round_reward",
    )
    termination_threshold: float = setting(
        0.5,
        "an imagined step is terminal when the head's probability exceeds this. On MinAtar Breakout a trained head caught "
        "49% of real terminations at 0.5 (0.1% false alarms) and 86% at 0.2 (1.1%)",
        number(0.0, 1.0, example=", e.g. 0.5"),
        legacy="model_termination_threshold",
    )
    termination_weight: float | None = setting(
        None,
        "the weight of terminal transitions in the termination head's cross-entropy (1: unweighted); an unweighted head "
        "flagged no real termination in two of four 100k-step Breakout runs, and on CartPole its imagined rows were 76% "
        "valid against 83% at 10. None: by observation, 10 for state vectors, 1 for images",
        optional(number(0.0, example=" (1: unweighted), e.g. 10"), "must be None (by observation) or a number > 0, e.g. 10"),
        legacy="model_termination_weight",
    )
    outcome_margin: float | None = setting(
        None,
        "planning also stops a rollout before the first step whose outcome the model is unsure of: a clipped reward farther "
        "than this from -1, 0 and 1, or (with the termination head) a termination probability farther than this from 0 and "
        "1. None: every outcome is accepted (the paper)",
        optional(number(0.0, 0.5), "must be None (accept every outcome) or in (0, 0.5), e.g. 0.2"),
        legacy="model_outcome_margin",
    )
    outcome_head: str = setting(
        "auto",
        'where the model reads the reward and the termination from: ``"bottleneck"``, heads on its hidden vector (Oh et '
        'al., Leibfried et al.; the paper), or ``"frames"``, a small network of the stack, the next frame and the action '
        '(``TransitionOutcome``), the reward as a class of -1, 0, 1. ``"auto"``: ``"frames"`` for state vectors '
        '(CartPole ends on a function of its next state), ``"bottleneck"`` for images',
        one_of(
            "auto",
            "bottleneck",
            "frames",
            why="must be 'auto' (by observation), 'bottleneck' (the paper's heads) or 'frames' (read from the transition's frames)",
        ),
        legacy="model_outcome_head",
    )


@dataclasses.dataclass(frozen=True)
class ModelTrainingSettings:
    """``model_training_kwargs``: when and how the environment model is trained (eq. 4 and its curriculum)."""

    learning_starts: int = setting(
        1000, "real steps collected before the model and validator start training", integer(0), legacy="model_learning_starts"
    )
    train_freq: int = setting(
        500,
        "train the model and the validator every ``train_freq`` real steps (not given in the paper). The default 500 with "
        "the doubled learning rates below gives the progress per real step of a round every 250 steps at the paper's rates "
        "for half the updates (``benchmarks/results/update_schedule.md``)",
        integer(1),
        legacy="model_train_freq",
    )
    gradient_steps: int = setting(25, "model updates per training round", integer(1), legacy="model_gradient_steps")
    batch_size: int | Sequence[int] = setting(
        (32, 32, 8),
        "minibatch size of the model updates, one per curriculum stage or one for all (paper: 32 for the 1- and 3-step "
        "stages, 8 for the 5-step one)",
        per_stage(integer(1), "must be an integer >= 1 or one per model_curriculum stage, e.g. (32, 32, 8)"),
        legacy="model_batch_size",
    )
    curriculum: Sequence[int] = setting(
        (1, 3, 5),
        "prediction horizons of the curriculum stages (paper: 1, then 3, then 5 steps)",
        integers(1, "must be a non-empty sequence of integers >= 1, e.g. (1, 3, 5)"),
        legacy="model_curriculum",
    )
    curriculum_switch: Sequence[int] = setting(
        (125_000, 250_000),
        "model updates after which each next stage starts (one fewer than stages). Paper: 125k 1-step updates (500k real "
        "steps) before the 3-step stage; 125k more are assumed for the 3-step stage",
        lambda v: (
            None
            if _is_sequence(v) and all(_is_int(s) and s >= 0 for s in v) and list(v) == sorted(v)
            else "must be increasing update counts"
        ),
        legacy="model_curriculum_switch",
    )
    learning_rate: float | Sequence[float] = setting(
        (2e-4, 2e-5, 2e-5),
        "the model's learning rate, one per stage or one for all (paper: 1e-4, then 1e-5; the default doubles them, for "
        "half the updates of 250-step rounds: ``train_freq``)",
        per_stage(number(0.0), "must be a positive float or one per model_curriculum stage"),
        legacy="model_learning_rate",
    )
    outcome_learning_rate: float = setting(
        1e-3,
        "the learning rate of the model's outcome heads, apart from its curriculum (``WorldModel.outcome_modules``: the "
        "``TransitionOutcome`` network with ``model_kwargs['outcome_head'] = \"frames\"``, the sampling model's heads), "
        "and of their retraining after a reset (``outcome_reset_interval``)",
        number(0.0, example=", e.g. 1e-3"),
        legacy="model_outcome_learning_rate",
    )
    outcome_batch_size: int | None = setting(
        None,
        "one-step windows of the recent buffer, drawn apart from each model update's batch, on which the model's outcome "
        "heads (``WorldModel.outcome_modules``) also learn in that update: their loss on those windows joins the model's. "
        "The heads cost about a quarter of a model update at 128 rows, and rare events come one or two to a batch of 32: "
        "fresh heads trained on 12,000 steps of an Asterix agent's play, judged on 6,000 more (42 rewards, 66 ends), "
        "called 304 rewards (17 right) and one at 28 ends after 3,000 updates of 32 rows, 40 (7) and 12 after 3,000 of "
        "64, 52 (16) and 12 after 1,500 of 128 (``benchmarks/results/studies/sampled_model.md``). None: the heads "
        "learn on the model's batch alone",
        optional(integer(1), "must be None (the model's batch alone) or a number of windows >= 1, e.g. 128"),
    )
    outcome_reset_interval: int | None = setting(
        None,
        "re-initialise the model's outcome heads (``WorldModel.outcome_modules``: the reward and termination read off "
        "the frames) every this many model updates and retrain them alone on the recent buffer (``outcome_reset_updates``). "
        "A remedy for heads stuck on their first data (primacy bias, Nikishin et al. 2022). On Asterix (online, seeds 1-2, "
        "500 and 2,000) the reset heads still called a reward at most episode ends and the return did not rise "
        "(``benchmarks/results/studies/sampled_model.md``). Counted from the model's creation (or re-creation after a "
        "divergence), at most once per training round. None: never",
        optional(integer(1), "must be None (never) or a number of model updates >= 1, e.g. 500"),
    )
    outcome_reset_updates: int = setting(
        6000,
        "updates of the re-initialised outcome heads alone, at ``outcome_learning_rate`` with the curriculum's first batch "
        "size, on windows of the recent buffer (``outcome_reset_interval``). Rare classes take many: on an Asterix agent's "
        "play, fresh heads after 2,000 updates of 32 called almost no reward or end, after 6,000 most of them "
        "(``benchmarks/outcome_heads.py``); about 10 ms an update on one CPU thread",
        integer(1),
    )


@dataclasses.dataclass(frozen=True)
class ValidatorTrainingSettings:
    """``validator_training_kwargs``: how the validator D is trained (eq. 6) and calibrated."""

    gradient_steps: int = setting(25, "validator updates per training round", integer(1), legacy="validator_gradient_steps")
    batch_size: int = setting(32, "minibatch size of the validator updates (m of eq. 6)", integer(1), legacy="validator_batch_size")
    learning_rate: float = setting(
        4e-4,
        "the validator's learning rate (not given in the paper): twice DCGAN's 2e-4, with its Adam betas (0.5, 0.999), for "
        "the validator's half as many rounds (``model_training_kwargs['train_freq']``)",
        number(0.0),
        legacy="validator_learning_rate",
    )
    fake_term: str = setting(
        "per_fake",
        'how eq. (6)\'s fake side is averaged: ``"per_fake"`` over the wrong predictions only, or ``"mean"`` over the '
        "batch, as eq. (6) writes it",
        one_of(*VALIDATOR_FAKE_TERMS),
        legacy="validator_fake_term",
    )
    horizon: int = setting(
        1,
        "where D's fakes come from. 1: G's one-step predictions from real stacks (paper). H > 1: G rolled out H steps "
        "along real windows, each imagined frame judged in its imagined context, as planning asks D about it",
        lambda v: None if _is_int(v) and v >= 1 else "must be an integer from 1 (the paper's one-step fakes) to recent_buffer_size, e.g. 5",
        legacy="validator_horizon",
    )
    real_quantile: float = setting(
        0.1,
        'q of the calibrated acceptance (``validator_acceptance="calibrated"``): the share of held-out real frames it may reject',
        number(0.0, 1.0, example=", e.g. 0.1"),
        legacy="validator_real_quantile",
    )


@dataclasses.dataclass(frozen=True)
class PlannerSettings:
    """``planner_kwargs``: how imagined rollouts choose their actions."""

    sticky_action_prob: float = setting(
        0.25,
        "probability of repeating the previous action inside a rollout (paper: 0.25)",
        number(0.0, 1.0, "both", " (paper: 0.25)"),
        legacy="sticky_action_prob",
    )
    exploration_floor: float = setting(
        0.0,
        "rollouts choose at random with probability ``max(exploration_rate, floor)`` (paper: 0, the live epsilon); logged "
        "as ``dyna/planning_exploration_rate``",
        number(0.0, 1.0, "both", " (0: the live epsilon)"),
        legacy="planning_exploration_floor",
    )
    random_first_action: bool = setting(
        False,
        "the first action of each rollout is uniformly random, a counterfactual of the real agent's choice",
        boolean,
        legacy="planning_random_first_action",
    )
    ground_truth_draws: int = setting(
        1,
        "N: with the emulator beside the learned model (``ground_truth_metrics``, ``ground_truth_acceptance``), an "
        "imagined step is correct when it is *valid*: equal (frame, rounded reward, termination) to one of N draws of "
        "the game restored with fresh random numbers (MinAtar; at least 64 to cover its support); 1: its frame equals "
        "the game's own next frame (exactness)",
        integer(1, " (1: exactness; 64: validity against 64 draws)"),
    )


@dataclasses.dataclass(frozen=True)
class ImaginedSettings:
    """``imagined_kwargs``: where accepted imagined transitions are stored and when their extra Q-updates run."""

    update_schedule: str = setting(
        "spread",
        'when the extra Q-updates of ``imagined_train_freq`` run: ``"spread"`` evenly over the real steps until the next '
        'planning round, or ``"burst"``, all at the first ``train()`` call after the round (how the published '
        "paper-settings grid ran)",
        one_of("spread", "burst"),
        legacy="imagined_update_schedule",
    )
    buffer_size: int | None = setting(
        10_000,
        "imagined transitions live in a separate buffer of that many transitions (the newest kept), so the real history "
        "stays whole and real frames can be stored once; None: they share the replay buffer with real ones and push out "
        "its oldest real rows (the paper's Dyna-Q buffer)",
        optional(integer(1), "must be None (imagined rows share the replay buffer) or an integer >= 1"),
        legacy="imagined_buffer_size",
    )
    batch_fraction: float | str = setting(
        "proportional",
        'with a separate imagined buffer, the imagined share of every Q-learning batch: ``"proportional"`` draws each '
        "batch row uniformly from all stored transitions, real and imagined; a number in (0, 1) is a set share (MBPO's "
        "real ratio)",
        lambda v: None if v == "proportional" or (_is_number(v) and 0.0 < v < 1.0) else "must be 'proportional' or in (0, 1), e.g. 0.5",
        legacy="imagined_batch_fraction",
    )


@dataclasses.dataclass(frozen=True)
class RecentBufferSettings:
    """``recent_buffer_kwargs``: the recent real transitions that train G and D and give planning its start states."""

    buffer_size: int = setting(
        10_000, "real transitions kept for model training and start states (paper: 10,000)", integer(1), legacy="recent_buffer_size"
    )


# keyword -> declaration, in the order of the constructor
GROUPS: dict[str, type] = {
    "model_kwargs": ModelSettings,
    "model_training_kwargs": ModelTrainingSettings,
    "validator_training_kwargs": ValidatorTrainingSettings,
    "planner_kwargs": PlannerSettings,
    "imagined_kwargs": ImaginedSettings,
    "recent_buffer_kwargs": RecentBufferSettings,
}
# the flat names of earlier releases -> (group keyword, key)
LEGACY_NAMES: dict[str, tuple[str, str]] = {
    field.metadata["legacy"]: (group, field.name)
    for group, cls in GROUPS.items()
    for field in dataclasses.fields(cls)
    if field.metadata["legacy"] is not None  # settings newer than the flat names have none
}
SWITCH_NAMES = tuple(field.name for field in dataclasses.fields(Switches))


@dataclasses.dataclass(frozen=True)
class DynaSettings:
    """All of DynaDQN's own settings, checked: the switches and one declaration object per group."""

    switches: Switches
    model: ModelSettings | None  # None for a model_class of the user's own, whose model_kwargs it checks itself
    model_training: ModelTrainingSettings
    validator_training: ValidatorTrainingSettings
    planner: PlannerSettings | None  # None for a planner_class of the user's own
    imagined: ImaginedSettings
    recent_buffer: RecentBufferSettings

    def per_stage(self, value: Any) -> tuple:
        """A setting given once for all curriculum stages or once per stage, as one value per stage."""
        return values_per_stage(value, len(self.model_training.curriculum))


def values_per_stage(value: Any, stages: int) -> tuple:
    """A setting given once for all ``stages`` curriculum stages or once per stage, as one value per stage."""
    return tuple(value) if _is_sequence(value) else (value,) * stages


def _label(group: str, key: str, legacy_given: set[str]) -> str:
    """The setting as the user wrote it: its flat legacy name when given so, else ``group['key']``."""
    legacy = next((name for name, place in LEGACY_NAMES.items() if place == (group, key)), None)
    return legacy if legacy in legacy_given else f"{group}[{key!r}]"


def _check_fields(instance: Any, label: Callable[[str], str]) -> None:
    for field in dataclasses.fields(instance):
        value = getattr(instance, field.name)
        problem = field.metadata["check"](value)
        if problem is not None:
            raise ValueError(f"{label(field.name)}={value!r} {problem}")


def resolve(
    switches: Mapping[str, Any],
    groups: Mapping[str, Mapping[str, Any] | None],
    legacy: Mapping[str, Any] | None = None,
    stacklevel: int = 3,
    unchecked: Collection[str] = (),
) -> DynaSettings:
    """
    Check every DynaDQN setting and return them as declaration objects. Raises a ValueError naming the first bad
    setting as the user wrote it, with the accepted values, before any environment or network is built.

    :param switches: the flat switches (missing ones take their defaults)
    :param groups: ``{"model_kwargs": {...}, ...}`` as given (None: the defaults)
    :param legacy: flat keywords of earlier releases (``model_train_freq=...``); each warns, naming its new place, and
        overrides the same key of its group
    :param unchecked: groups that go to a user's class as they are (``model_kwargs`` with a ``model_class`` of one's
        own): its declaration object is then None
    :param stacklevel: of the ``DeprecationWarning``, to point at the user's call
    """
    legacy = dict(legacy or {})
    for name in legacy:
        if name not in LEGACY_NAMES:
            raise TypeError(f"DynaDQN got an unexpected keyword argument {name!r}")
        group, key = LEGACY_NAMES[name]
        warnings.warn(f"DynaDQN: {name}= is deprecated: pass {group}={{{key!r}: ...}} instead", DeprecationWarning, stacklevel=stacklevel)
    unknown = set(switches) - set(SWITCH_NAMES)
    if unknown:
        raise TypeError(f"DynaDQN got unexpected keyword arguments {sorted(unknown)}")
    built: dict[str, Any] = {}
    for group, cls in GROUPS.items():
        given = groups.get(group) or {}
        if not isinstance(given, Mapping):
            raise ValueError(f"{group}={given!r} must be a dict of {cls.__name__} keys: {[f.name for f in dataclasses.fields(cls)]}")
        keys = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(given) - keys)
        if bad and group not in unchecked:
            raise ValueError(f"{group}: unknown key(s) {bad}; {cls.__name__} has {sorted(keys)}")
        values = dict(given)
        values.update({LEGACY_NAMES[name][1]: value for name, value in legacy.items() if LEGACY_NAMES[name][0] == group})
        if group in unchecked:
            built[group.removesuffix("_kwargs")] = None
            continue
        for key in ("curriculum", "curriculum_switch"):  # sequences from YAML lists stay comparable to tuples
            if key in values and _is_sequence(values[key]):
                values[key] = tuple(values[key])
        instance = cls(**values)
        _check_fields(instance, functools.partial(_label, group, legacy_given=set(legacy)))
        built[group.removesuffix("_kwargs")] = instance
    switch_object = Switches(**switches)
    _check_fields(switch_object, lambda name: name)
    settings = DynaSettings(switches=switch_object, **built)
    _check_across(settings, lambda group, key: _label(group, key, set(legacy)))
    return settings


def _check_across(settings: DynaSettings, label: Callable[[str, str], str]) -> None:
    """The checks that relate settings of different groups."""

    def require(ok: bool, message: str) -> None:
        if not ok:
            raise ValueError(message)

    s, training = settings.switches, settings.model_training
    stages = len(training.curriculum)
    switch = training.curriculum_switch
    require(
        len(switch) == stages - 1,
        f"{label('model_training_kwargs', 'curriculum_switch')}={switch!r} must hold {stages - 1} increasing update counts, "
        f"one per stage after the first of {label('model_training_kwargs', 'curriculum')}",
    )
    for key, what in (("learning_rate", "a positive float"), ("batch_size", "an integer >= 1")):
        value = getattr(training, key)
        require(
            len(settings.per_stage(value)) == stages,
            f"{label('model_training_kwargs', key)}={value!r} must be {what} or one per model_curriculum stage",
        )
    recent = settings.recent_buffer.buffer_size
    require(
        settings.validator_training.horizon <= recent,
        f"{label('validator_training_kwargs', 'horizon')}={settings.validator_training.horizon!r} must be an integer from 1 (the paper's one-step fakes) "
        f"to recent_buffer_size ({recent}), e.g. 5",
    )
    require(
        not (s.planning_model == "emulator" and s.ground_truth_acceptance),
        f"ground_truth_acceptance={s.ground_truth_acceptance!r} judges the learned model's steps: it needs planning_model='learned'",
    )
    if s.planning_horizon > 0:
        require(
            recent >= max(training.curriculum) + 1,
            f"{label('recent_buffer_kwargs', 'buffer_size')}={recent} is smaller than one training window "
            f"({max(training.curriculum)} transitions of model_curriculum, plus one)",
        )


def check_acceptance_class(acceptance_class: Any) -> None:
    """``acceptance_class`` is None or an ``AcceptanceRule`` subclass."""
    from sb3_dyna.interfaces import AcceptanceRule

    if acceptance_class is not None and not (isinstance(acceptance_class, type) and issubclass(acceptance_class, AcceptanceRule)):
        raise ValueError(f"acceptance_class={acceptance_class!r} must be a subclass of sb3_dyna.interfaces.AcceptanceRule (or None)")


def check_dqn_settings(
    settings: DynaSettings, initial_eps: float, final_eps: float, optimize_memory_usage: bool, n_steps: int, replay_buffer_class: Any
) -> None:
    """The DQN settings that planning constrains, checked beside DynaDQN's own."""
    from sb3_dyna.buffers import DynaReplayBuffer

    for name, value in (("exploration_initial_eps", initial_eps), ("exploration_final_eps", final_eps)):
        if not (_is_number(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"{name}={value!r} must be in [0, 1]")
    if settings.switches.planning_horizon == 0:
        return
    if optimize_memory_usage and settings.imagined.buffer_size is None:
        raise ValueError(
            "optimize_memory_usage=True with planning needs imagined transitions stored apart (shared imagined rows would "
            "overwrite next observations): set imagined_kwargs={'buffer_size': 10_000}, optimize_memory_usage=False or planning_horizon=0"
        )
    if n_steps != 1:
        raise ValueError(
            f"n_steps={n_steps} is not supported with planning (imagined rows would corrupt n-step returns): use n_steps=1 or planning_horizon=0"
        )
    if replay_buffer_class is not None and not (
        isinstance(replay_buffer_class, type) and issubclass(replay_buffer_class, DynaReplayBuffer)
    ):
        raise ValueError(
            f"replay_buffer_class={getattr(replay_buffer_class, '__name__', replay_buffer_class)} must subclass DynaReplayBuffer when planning"
        )


def default(name: str) -> Any:
    """The declared default of a switch, or of the grouped setting a flat name of earlier releases points to."""
    if name in SWITCH_NAMES:
        return getattr(Switches, name)
    group, key = LEGACY_NAMES[name]
    return getattr(GROUPS[group], key)


def grouped(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """
    Keyword arguments with the flat names of 0.1 moved into their groups (no warning): for settings written in those
    names, such as the benchmark methods' switches or a config of 0.1. A flat name overrides the same key given in
    its group.
    """
    out = {key: value for key, value in kwargs.items() if key not in LEGACY_NAMES}
    for name, value in kwargs.items():
        if name in LEGACY_NAMES:
            group, key = LEGACY_NAMES[name]
            out[group] = {**(out.get(group) or {}), key: value}
    return out


def layered(base: Mapping[str, Any], layer: Mapping[str, Any]) -> dict[str, Any]:
    """``layer`` over ``base``: a value of ``layer`` wins, key by key inside a ``*_kwargs`` group (a new dict, so a
    layer's own group dicts are never shared out)."""
    out = dict(base)
    for key, value in layer.items():
        if key in GROUPS and isinstance(value, Mapping):
            value = {**(out[key] if isinstance(out.get(key), Mapping) else {}), **value}
        out[key] = value
    return out


def merged(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """
    Settings given in layers (a zoo config's entry, then what a variant or a benchmark method sets over it), each
    layer grouped as by ``grouped`` and laid over the ones before by ``layered``: a layer that sets one model
    setting keeps the others of the entry's ``model_kwargs``.
    """
    out: dict[str, Any] = {}
    for layer in layers:
        out = layered(out, grouped(layer))
    return out


def split_legacy(kwargs: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split keyword arguments into grouped/switch ones and flat legacy ones."""
    legacy = {k: v for k, v in kwargs.items() if k in LEGACY_NAMES}
    return {k: v for k, v in kwargs.items() if k not in LEGACY_NAMES}, legacy


# --- documentation made from the declarations -----------------------------------------------------------
def _summary(cls: type) -> str:
    """A group's docstring without its keyword: what the group configures."""
    return (cls.__doc__ or "").split(": ", 1)[1]


def _format_default(value: Any) -> str:
    if isinstance(value, float) and value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e5):
        return f"{value:g}"
    if isinstance(value, tuple) and all(isinstance(x, float) for x in value):
        return "(" + ", ".join(f"{x:g}" for x in value) + ")"
    return repr(value)


def param_docs() -> str:
    """The ``:param:`` lines of DynaDQN's own settings, for the constructor's docstring."""
    lines = []
    for field in dataclasses.fields(Switches):
        lines.append(f":param {field.name}: {field.metadata['doc']} (default ``{_format_default(field.default)}``)")
    for group, cls in GROUPS.items():
        keys = ", ".join(f"``{f.name}``" for f in dataclasses.fields(cls))
        lines.append(f":param {group}: {_summary(cls)} Keys: {keys} (``sb3_dyna.settings.{cls.__name__}``)")
    return "\n".join(textwrap.fill(line, 116, subsequent_indent="    ", break_on_hyphens=False) for line in lines)


def migration_markdown() -> str:
    """The docs' migration page: each flat keyword of 0.1 and where it lives now."""
    out = [
        "# Migrating from flat keywords (0.1)",
        "",
        "Generated from `sb3_dyna/settings.py` by `python docs/generate.py`; do not edit by hand.",
        "",
        "Until 0.1 every setting was a flat keyword of `DynaDQN`. The method switches stay flat; the others moved into one",
        "`*_kwargs` dictionary per component. The old names still work and warn (`DeprecationWarning`), naming the new",
        "place; a flat keyword given beside its group overrides the group's key. Zips saved by 0.1 load as they are.",
        "",
        "```python",
        'DynaDQN("CnnPolicy", env, model_train_freq=250, sticky_action_prob=0.1)              # 0.1',
        'DynaDQN("CnnPolicy", env, model_training_kwargs={"train_freq": 250}, planner_kwargs={"sticky_action_prob": 0.1})',
        "```",
        "",
        "In YAML files the same: `model_training_kwargs: {train_freq: 250}`.",
        "",
        "| 0.1 keyword | now |",
        "| --- | --- |",
    ]
    out += [f"| `{name}` | `{group}[{key!r}]` |" for name, (group, key) in LEGACY_NAMES.items()]
    return "\n".join(out) + "\n"


def settings_markdown() -> str:
    """The docs' settings page: every setting with its default and documentation, grouped as the constructor takes them."""
    out = [
        "# Settings",
        "",
        "Generated from the declarations in `sb3_dyna/settings.py` by `python docs/generate.py`; do not edit by hand.",
        "The DQN settings (`learning_rate`, `buffer_size`, ...) are Stable-Baselines3's.",
        "",
        "## Method switches (flat keyword arguments)",
        "",
        "| setting | default | meaning |",
        "| --- | --- | --- |",
    ]
    out += [f"| `{f.name}` | `{_format_default(f.default)}` | {f.metadata['doc']} |" for f in dataclasses.fields(Switches)]
    for group, cls in GROUPS.items():
        out += [
            "",
            f"## `{group}`",
            "",
            _summary(cls),
            "",
            "| key | default | flat name until 0.1 | meaning |",
            "| --- | --- | --- | --- |",
        ]
        out += [
            f"| `{f.name}` | `{_format_default(f.default)}` | {f'`{legacy}`' if (legacy := f.metadata['legacy']) else '(none)'} | "
            f"{f.metadata['doc']} |"
            for f in dataclasses.fields(cls)
        ]
    return "\n".join(out).replace("``", "`") + "\n"
