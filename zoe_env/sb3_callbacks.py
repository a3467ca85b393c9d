"""SB3 callbacks of the residual agents (this module imports stable-baselines3: the rl extra).

rl-baselines3-zoo reads them from a hyperparameter file's ``callback`` list, and
``agents/train_residual.py`` passes the same list to ``learn``, so both trainers start alike.
"""

from __future__ import annotations

import math

from stable_baselines3.common.callbacks import BaseCallback

from zoe_env.residual import start_at_base

__all__ = ["AuthoritySchedule", "StartAtBase"]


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


class AuthoritySchedule(BaseCallback):
    """Ramp the training envs' residual authority from 0 to 1 over the run's first ``ramp_steps`` env steps.

    The authority multiplies the correction's scale (``ResidualAction.set_authority``): at 0 every
    training step drives the base itself whatever the actor asks, and it grows linearly with the
    run's env steps (``num_timesteps``) until the correction has its full scale. Validation and a
    saved agent act at full authority.
    """

    def __init__(self, ramp_steps: int = 20_000, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(ramp_steps, bool) or not isinstance(ramp_steps, int) or ramp_steps < 1:
            raise ValueError(
                f"AuthoritySchedule ramp_steps must be an integer >= 1 (env steps), got {ramp_steps!r}"
            )
        self.ramp_steps = ramp_steps
        self.authority = math.nan

    def _apply(self) -> None:
        authority = min(1.0, self.num_timesteps / self.ramp_steps)
        if authority != self.authority:
            self.training_env.env_method("set_authority", authority)
            self.authority = authority

    def _on_training_start(self) -> None:
        self._apply()

    def _on_step(self) -> bool:
        self._apply()
        return True
