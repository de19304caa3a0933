"""
The networks of the Dyna loop, built from a DynaDQN's settings: the world model G, the validator D, their
optimizers, the trainer that fits them and the planner that rolls them out. Built at setup, and again from scratch
after a divergence; the recent buffer and the emulator stay (the emulator reads the live environment, so
``DynaDQN._setup_learn`` attaches it, after load or set_env too).
"""

import dataclasses
from typing import Any

from sb3_dyna.emulator import make_emulator
from sb3_dyna.env_model import EnvironmentModel, resolve_arch
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import WorldModel
from sb3_dyna.sampled_model import SampledWorldModel
from sb3_dyna.trainer import DynamicsTrainer, fused_adam

# the world models shipped, by the names a YAML file can give them (``model_class: sampled``), as SB3 names policies
MODEL_CLASSES: dict[str, type[WorldModel]] = {"oh2015": EnvironmentModel, "sampled": SampledWorldModel}


def resolve_model_class(model_class: type[WorldModel] | str) -> type[WorldModel]:
    """``model_class`` as a class: one of ``MODEL_CLASSES`` by name, or a ``WorldModel`` subclass as given."""
    if isinstance(model_class, str):
        if model_class not in MODEL_CLASSES:
            raise ValueError(f"model_class={model_class!r} is unknown: use one of {sorted(MODEL_CLASSES)} or a WorldModel subclass")
        return MODEL_CLASSES[model_class]
    if not (isinstance(model_class, type) and issubclass(model_class, WorldModel)):
        raise TypeError(
            f"model_class must be a subclass of sb3_dyna.interfaces.WorldModel or one of {sorted(MODEL_CLASSES)}, got {model_class!r}"
        )
    return model_class


def check_fits_env(model: Any) -> None:
    """Raise before training when the frame layout or the model preset does not fit the observations, or no emulator
    exists where planning asks for one."""
    spec = FrameSpec(model.observation_space, model.frame_stack, model.frame_loss_clip)
    if model.settings.model is not None:
        resolve_arch(model.settings.model.arch, spec)
    if model.needs_emulator:
        assert model.env is not None
        make_emulator(model.env, model.emulator_class)


def build_dynamics(model: Any) -> None:
    """
    Set ``env_model``, ``env_model_optimizer``, ``validator``, ``validator_optimizer``, ``trainer`` and ``planner`` of
    a DynaDQN, freshly initialised from its classes and settings.
    """
    spec, n_actions, settings = model.frame_spec, int(model.action_space.n), model.settings
    training = settings.model_training
    model.env_model = model.env_model_optimizer = model.validator = model.validator_optimizer = model.trainer = None
    if model.uses_learned_model:
        arch = resolve_arch(model.model_kwargs.get("arch", "auto"), spec)
        # the default model takes its declared settings (ModelSettings), a user's class its model_kwargs as given
        model_kwargs = model.model_kwargs if settings.model is None else {**dataclasses.asdict(settings.model), "arch": arch}
        model.env_model = model.model_class(spec, n_actions, **model_kwargs).to(model.device)
        heads_settings = {
            "outcome_reset_interval": (training.outcome_reset_interval, "re-initialises the model's outcome heads"),
            "outcome_batch_size": (training.outcome_batch_size, "trains the model's outcome heads on batches of their own"),
        }
        for name, (value, what) in heads_settings.items():
            if value is not None and not model.env_model.outcome_modules():
                raise ValueError(
                    f"model_training_kwargs[{name!r}]={value} {what}, and {type(model.env_model).__name__} (with these "
                    "model_kwargs) has none apart (WorldModel.outcome_modules is empty): use model_class='sampled' without "
                    "event_first, the default model with model_kwargs={'outcome_head': 'frames'}, or None"
                )
        groups = model.env_model.parameter_groups(training.outcome_learning_rate)
        model.env_model_optimizer = fused_adam(groups, float(settings.per_stage(training.learning_rate)[0]), model.device)
        if model.use_validator:
            model.validator = model.validator_class(spec, n_actions, arch, **model.validator_kwargs).to(model.device)
            lr = settings.validator_training.learning_rate
            model.validator_optimizer = fused_adam(model.validator.parameters(), lr, model.device, betas=(0.5, 0.999))  # DCGAN
        model.trainer = DynamicsTrainer(
            model.env_model, model.validator, model.env_model_optimizer, model.validator_optimizer,
            model.recent_buffer, model.device, model.max_grad_norm,
        )  # fmt: skip
    previous = model.__dict__.get("planner")
    acceptance = None if model.acceptance_class is None else model.acceptance_class(**model.acceptance_kwargs)
    planner_kwargs = model.planner_kwargs if settings.planner is None else dataclasses.asdict(settings.planner)
    model.planner = model.planner_class(
        spec, model.env_model, model.validator, model.q_net, n_actions, model.planning_horizon, model._acceptance_threshold,
        **planner_kwargs, emulator=None if previous is None else previous.emulator,
        ground_truth_acceptance=model.ground_truth_acceptance, acceptance=acceptance,
    )  # fmt: skip
    model.planner.recent_buffer = model.recent_buffer
