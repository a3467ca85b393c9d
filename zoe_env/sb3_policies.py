"""SB3 policies and algorithms of the residual agents (this module imports stable-baselines3: the rl extra).

:class:`AsymmetricSACPolicy` is SAC's ``MultiInputPolicy`` whose actor reads only the
``"observation"`` key of a residual env's Dict observation (``ResidualConfig.critic_truth``)
and whose critics read every key, the simulator's truth included: the critic judges an action
with what the actor cannot know, and the trained actor needs nothing but the rover's sensing.

:class:`CriticFirstSAC` is SAC whose actor stays exactly as it started (at its base, with
``start_at_base``) for its first ``actor_delay`` gradient steps while the critics learn: the
actor then follows a critic that has seen data, not a random one. Its ``actor_lr_scale`` moves
the actor at that fraction of the critics' learning rate (two timescales: the critic keeps up
with the actor it judges).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import Actor, MultiInputPolicy

from zoe_env.residual import ACTOR_KEY

__all__ = ["ActorView", "AsymmetricSACPolicy", "CriticFirstSAC"]


class ActorView(BaseFeaturesExtractor):
    """The features of one key of a Dict observation, flattened: the part the actor may see."""

    def __init__(self, observation_space: gym.spaces.Dict, key: str = ACTOR_KEY) -> None:
        if not isinstance(observation_space, gym.spaces.Dict) or key not in observation_space.spaces:
            raise ValueError(
                f"ActorView needs a Dict observation with the key {key!r} (a residual env with "
                f"critic_truth), got {observation_space}"
            )
        super().__init__(observation_space, get_flattened_obs_dim(observation_space[key]))
        self.reads_only = key  # the one key it reads (ResidualPolicy.load checks it)
        self.flatten = torch.nn.Flatten()

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        out: torch.Tensor = self.flatten(observations[self.reads_only])
        return out


class AsymmetricSACPolicy(MultiInputPolicy):
    """SAC whose actor sees the ``"observation"`` key only and whose critics see every key."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        if kwargs.get("share_features_extractor"):
            raise ValueError("AsymmetricSACPolicy cannot share the features extractor: the actor's sees less")
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        assert isinstance(self.observation_space, gym.spaces.Dict)
        return super().make_actor(ActorView(self.observation_space))


class CriticFirstSAC(SAC):
    """SAC whose actor (and its gSDE noise) does not move for the first ``actor_delay`` gradient
    steps: its learning rate is 0 until then, and its optimizer starts afresh when it moves.
    From then on the actor's learning rate is ``actor_lr_scale`` times the critics' (in (0, 1]).

    Saved and loaded as SAC is; ``stable_baselines3.SAC.load`` runs a saved one as a policy.
    """

    def __init__(self, *args: Any, actor_delay: int = 0, actor_lr_scale: float = 1.0, **kwargs: Any) -> None:
        if isinstance(actor_delay, bool) or not isinstance(actor_delay, int) or actor_delay < 0:
            raise ValueError(f"actor_delay must be an integer >= 0 (gradient steps), got {actor_delay!r}")
        if (
            isinstance(actor_lr_scale, bool)
            or not isinstance(actor_lr_scale, (int, float))
            or not 0.0 < actor_lr_scale <= 1.0
        ):
            raise ValueError(f"actor_lr_scale must be a number in (0, 1], got {actor_lr_scale!r}")
        self.actor_delay = actor_delay
        self.actor_lr_scale = float(actor_lr_scale)
        self.actor_released = actor_delay == 0
        super().__init__(*args, **kwargs)

    def _update_learning_rate(self, optimizers: Any) -> None:
        super()._update_learning_rate(optimizers)
        if self._n_updates < self.actor_delay:
            for group in self.actor.optimizer.param_groups:
                group["lr"] = 0.0
            return
        if not self.actor_released:  # the moments gathered at rate 0 are not the actor's to keep
            self.actor.optimizer.state.clear()
            self.actor_released = True
        if self.actor_lr_scale != 1.0:
            for group in self.actor.optimizer.param_groups:
                group["lr"] *= self.actor_lr_scale
