"""SB3 policies of the residual agents (this module imports stable-baselines3: the rl extra).

:class:`AsymmetricSACPolicy` is SAC's ``MultiInputPolicy`` whose actor reads only the
``"observation"`` key of a residual env's Dict observation (``ResidualConfig.critic_truth``)
and whose critics read every key, the simulator's truth included: the critic judges an action
with what the actor cannot know, and the trained actor needs nothing but the rover's sensing.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import Actor, MultiInputPolicy

from zoe_env.residual import ACTOR_KEY

__all__ = ["ActorView", "AsymmetricSACPolicy"]


class ActorView(BaseFeaturesExtractor):
    """The features of one key of a Dict observation, flattened: the part the actor may see."""

    def __init__(self, observation_space: gym.spaces.Dict, key: str = ACTOR_KEY) -> None:
        if not isinstance(observation_space, gym.spaces.Dict) or key not in observation_space.spaces:
            raise ValueError(
                f"ActorView needs a Dict observation with the key {key!r} (a residual env with "
                f"critic_truth), got {observation_space}"
            )
        super().__init__(observation_space, get_flattened_obs_dim(observation_space[key]))
        self.key = key
        self.flatten = torch.nn.Flatten()

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        out: torch.Tensor = self.flatten(observations[self.key])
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
