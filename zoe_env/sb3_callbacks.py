"""SB3 callbacks of the residual agents (this module imports stable-baselines3: the rl extra).

rl-baselines3-zoo reads them from a hyperparameter file's ``callback`` list, and
``agents/train_residual.py`` passes the same list to ``learn``, so both trainers start alike.
"""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

from zoe_env.residual import start_at_base

__all__ = ["StartAtBase"]


class StartAtBase(BaseCallback):
    """Zero the actor's output layer when a fresh agent's training starts: its first action is its base's.

    It runs before the first env step (the warm-up's included), so that no step of the run, nor
    an agent saved untrained, drives anything but the base and the policy's own noise. An agent
    already started so (``zoe_started_at_base``, saved with it: the zoo's ``-i`` continues one)
    is left as it is.
    """

    def _on_training_start(self) -> None:
        if not getattr(self.model, "zoe_started_at_base", False):
            start_at_base(self.model)

    def _on_step(self) -> bool:
        return True
