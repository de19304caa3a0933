"""
Compatibility with 0.1, where every setting was a flat keyword of DynaDQN and some state lived in private
attributes: reading the flat names, restoring a zip saved then, and checking settings given either way.
"""

import warnings
from typing import Any

from sb3_dyna import settings as settings_module
from sb3_dyna.diagnostics import PlanningDiagnostics
from sb3_dyna.dynamics import resolve_model_class
from sb3_dyna.env_model import EnvironmentModel
from sb3_dyna.planner import Planner
from sb3_dyna.schedules import ImaginedUpdates
from sb3_dyna.settings import GROUPS, LEGACY_NAMES, SWITCH_NAMES
from sb3_dyna.validator import Validator

# what a model saved before a keyword existed gets for it
CLASS_DEFAULTS: dict[str, Any] = {
    "model_class": EnvironmentModel,
    "validator_class": Validator,
    "planner_class": Planner,
    "acceptance_class": None,
    "validator_kwargs": {},
    "acceptance_kwargs": {},
}


def unchecked_groups(model_class: type, planner_class: type) -> tuple[str, ...]:
    """
    ``model_kwargs`` and ``planner_kwargs`` go as given to a ``model_class`` / ``planner_class`` of the user's own
    (its declarations are its signature); the defaults' are checked against ``ModelSettings`` / ``PlannerSettings``.
    """
    own = {"model_kwargs": model_class is not EnvironmentModel, "planner_kwargs": planner_class is not Planner}
    return tuple(group for group, is_own in own.items() if is_own)


def read_legacy_attribute(model: Any, name: str) -> Any:
    """``model.<flat name of 0.1>``: the grouped setting it became, with a ``DeprecationWarning``."""
    if name not in LEGACY_NAMES or "settings" not in model.__dict__:
        raise AttributeError(f"{type(model).__name__!r} object has no attribute {name!r}")
    group, key = LEGACY_NAMES[name]
    section = group.removesuffix("_kwargs")
    warnings.warn(f"DynaDQN.{name} is deprecated: read settings.{section}.{key}", DeprecationWarning, stacklevel=3)
    declared = getattr(model.settings, section)
    return getattr(model, group)[key] if declared is None else getattr(declared, key)


def restore_saved_settings(model: Any) -> None:
    """
    ``model.settings`` from what ``load`` restored: the grouped ``*_kwargs`` of this release, or the flat attributes
    and private counters of a model saved by 0.1, moved into their groups and objects.
    """
    state = model.__dict__
    legacy = {name: state.pop(name) for name in list(state) if name in LEGACY_NAMES}
    for name, value in legacy.items():
        group, key = LEGACY_NAMES[name]
        # a copy: a group given to load() (rl_zoo3's --trained-agent passes the YAML entry's) is the caller's dict;
        # its keys win over the zip's, as SB3's load lets its keyword arguments win over the saved attributes
        state[group] = {key: value, **(state.get(group) or {})}
    for group in GROUPS:
        state.setdefault(group, {})
    for name, value in CLASS_DEFAULTS.items():
        state.setdefault(name, value)
    switches = {name: state[name] for name in SWITCH_NAMES if name in state}
    groups = {group: state[group] for group in GROUPS}
    model.settings = settings_module.resolve(switches, groups, unchecked=unchecked_groups(model.model_class, model.planner_class))
    if "_imagined_credit" in state:  # 0.1 kept the extra-update counters as private attributes
        prefixes = ("_imagined_credit", "_pending_extra", "_extra_update", "_last_train")
        saved = {name: state.pop(name) for name in list(state) if name.startswith(prefixes)}
        schedule = model.settings.imagined.update_schedule
        model.imagined_updates = ImaginedUpdates.from_legacy(model.imagined_train_freq or 1, schedule, model.planning_freq, saved)
    if "diagnostics" not in state or legacy:
        tallies = (state.pop(name, None) for name in ("_truth_totals", "_first_action_totals", "_row_event_totals"))
        model.diagnostics = PlanningDiagnostics.from_legacy(*tallies)


def check_settings(settings: dict[str, Any]) -> None:
    """
    Validate DynaDQN keyword arguments, grouped or flat, without an environment (YAML files before training).

    :param settings: keyword arguments of the constructor; missing ones take their defaults
    :raises ValueError: naming the first bad setting
    """
    grouped, legacy = settings_module.split_legacy(settings)
    switches = {name: grouped[name] for name in SWITCH_NAMES if name in grouped}
    unchecked = unchecked_groups(resolve_model_class(grouped.get("model_class", EnvironmentModel)), grouped.get("planner_class", Planner))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        resolved = settings_module.resolve(switches, {group: grouped.get(group) for group in GROUPS}, legacy, unchecked=unchecked)
    settings_module.check_dqn_settings(
        resolved, grouped.get("exploration_initial_eps", 1.0), grouped.get("exploration_final_eps", 0.01),
        grouped.get("optimize_memory_usage", False), grouped.get("n_steps", 1), None,
    )  # fmt: skip


def regroup_optimizer_state(model: Any, params: dict[str, Any]) -> None:
    """
    A world model's optimizer state saved in one parameter group, loaded into a class that now makes several (the
    sampling model's outcome heads train at their own rate since after its first zips were saved): each
    parameter's Adam moments move to where that parameter sits now, and the one saved group's settings go to the
    first group (the frames', whose learning rate the curriculum sets), the other groups keep their own. Any other
    mismatch is left to torch's own error.

    :param model: the DynaDQN being loaded, its networks built
    :param params: the state dicts ``load`` is about to set, changed in place
    """
    optimizer, saved = model.__dict__.get("env_model_optimizer"), params.get("env_model_optimizer")
    if optimizer is None or saved is None or len(saved["param_groups"]) != 1 or len(optimizer.param_groups) == 1:
        return
    parameters = list(model.env_model.parameters())
    if len(saved["param_groups"][0]["params"]) != len(parameters):
        return
    position = {id(p): k for k, p in enumerate(parameters)}  # a single group held them in parameters() order
    now = [position[id(p)] for group in optimizer.param_groups for p in group["params"]]
    current = optimizer.state_dict()["param_groups"]
    first = {**saved["param_groups"][0], "params": current[0]["params"]}
    params["env_model_optimizer"] = {
        "state": {index: saved["state"][old] for index, old in enumerate(now) if old in saved["state"]},
        "param_groups": [first, *current[1:]],
    }
