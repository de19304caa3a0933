"""The model-learning callback: refines the environment model and the validator from real experience."""

from typing import TYPE_CHECKING

from stable_baselines3.common.callbacks import BaseCallback

if TYPE_CHECKING:
    from sb3_dyna.dyna_dqn import DynaDQN


class ModelLearningCallback(BaseCallback):
    """
    Every ``model_training_kwargs["train_freq"]`` real steps after its ``learning_starts``, trains the environment model
    (``gradient_steps`` updates of eq. 4) and then the validator (``validator_training_kwargs["gradient_steps"]`` updates
    of eq. 6), so D is retrained whenever G is refined. ``DynaDQN.learn()`` adds it to the user's callbacks.

    :param verbose: verbosity level
    """

    model: "DynaDQN"

    def _on_step(self) -> bool:
        if self.model.model_update_due:
            self.model.train_dynamics()
        return True
