"""Network pieces on stable-baselines3's policy classes: a frozen observation standardiser, the
deterministic action a policy is fitted and evaluated on, and weight transfer for ``--init-from``.

Observation normalisation is a layer of the policy (:class:`Standardize`, SB3's
``features_extractor_class``) rather than SB3's ``VecNormalize`` wrapper: its mean and std are
buffers of the policy's state dict, so they travel inside ``model.zip`` (to ``evaluate``, to a
fine-tuning run's ``--init-from``, to an exact checkpoint) with nothing beside it to keep in
step. They are set once, from the first observations a run sees (the expert's demonstrations
for BC/DAgger, a rollout of zero actions for PPO/SAC), and frozen: a policy's input never drifts
under it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["Standardize", "SetEncoder", "set_standardizer", "deterministic_actions", "transfer_weights", "set_log_std",
           "SplitMlp", "CentralCriticPolicy"]


class Standardize(BaseFeaturesExtractor):
    """Flatten, then ``(obs - mean) / std`` with frozen buffers (identity until
    :func:`set_standardizer` sets them), clipped to [-10, 10]."""

    def __init__(self, observation_space: spaces.Box) -> None:
        dim = int(np.prod(observation_space.shape))
        super().__init__(observation_space, dim)
        self.mean: torch.Tensor
        self.std: torch.Tensor
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        x = observations.reshape(observations.shape[0], -1)
        return torch.clamp((x - self.mean) / self.std, -10.0, 10.0)


class SetEncoder(Standardize):
    """A permutation-invariant features extractor over the relative observation (deep sets).

    The observation (R = 16 + 8 k + 5 n, :func:`tdoa_env.envs.interface.relative_features`) is
    standardised (frozen statistics, as :class:`Standardize`, tied across the slots of a set so
    that no slot is special), then split into the UAV's own 16 features, the k set members' rows
    of 8 and the n nearest neighbours' rows of 5. Each member row and each neighbour row goes
    through its own shared MLP (``width`` units, two layers); the members are pooled by mean and
    max, the neighbours by the mean and max over the rows that are UAVs (a row's 5th entry, the
    padding flag, read before standardising). Features: own MLP, member mean and max, neighbour
    mean and max: ``5 width`` in all. Reordering the members or the neighbours leaves them
    unchanged (a property test checks both); the MLP over the flat vector sees each slot as
    its own input.

    ``ValueError`` for an observation that is not the relative layout (its length must be
    16 + 8 k + 5 n for the envs' n, :data:`~tdoa_env.envs.interface.RELATIVE_NEIGHBOURS`)."""

    EGO = 16
    MEMBER = 8
    NEIGHBOUR = 5

    def __init__(self, observation_space: spaces.Box, width: int = 64) -> None:
        from tdoa_env.envs.interface import RELATIVE_NEIGHBOURS

        dim = int(np.prod(observation_space.shape))
        n = RELATIVE_NEIGHBOURS
        k, rest = divmod(dim - self.EGO - self.NEIGHBOUR * n, self.MEMBER)
        if len(observation_space.shape) != 1 or k < 1 or rest:
            raise ValueError(f"the set encoder reads the relative observation (16 + 8 k + {5 * n} features), got "
                             f"shape {observation_space.shape}: train it with --env parallel --observation relative")
        BaseFeaturesExtractor.__init__(self, observation_space, 5 * width)
        self.k, self.n = k, n
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

        def mlp(inputs: int) -> nn.Sequential:
            return nn.Sequential(nn.Linear(inputs, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())

        self.ego = mlp(self.EGO)
        self.member = mlp(self.MEMBER)
        self.neighbour = mlp(self.NEIGHBOUR)

    def _tied(self, v: torch.Tensor) -> torch.Tensor:
        """``v`` (R,) with each set's slots given their mean over the slots."""
        e, k, n = self.EGO, self.k, self.n
        mid = e + self.MEMBER * k
        members = v[e:mid].reshape(k, self.MEMBER).mean(0).repeat(k)
        neighbours = v[mid:].reshape(n, self.NEIGHBOUR).mean(0).repeat(n)
        return torch.cat([v[:e], members, neighbours])

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        raw = observations.reshape(observations.shape[0], -1)
        x = torch.clamp((raw - self._tied(self.mean)) / self._tied(self.std), -10.0, 10.0)
        b, e, k, n = x.shape[0], self.EGO, self.k, self.n
        mid = e + self.MEMBER * k
        own = self.ego(x[:, :e])
        members = self.member(x[:, e:mid].reshape(b, k, self.MEMBER))  # (B, k, W)
        nb = self.neighbour(x[:, mid:].reshape(b, n, self.NEIGHBOUR))  # (B, n, W)
        real = (raw[:, mid:].reshape(b, n, self.NEIGHBOUR)[..., 4:5] > 0.5).to(nb.dtype)  # (B, n, 1)
        count = real.sum(1).clamp(min=1.0)
        nb_mean = (nb * real).sum(1) / count
        nb_max = torch.where(real > 0, nb, torch.zeros_like(nb)).amax(1)  # ReLU outputs: 0 is the floor
        return torch.cat([own, members.mean(1), members.amax(1), nb_mean, nb_max], -1)


def _standardizers(policy: Any) -> list[Standardize]:
    return [m for m in policy.modules() if isinstance(m, Standardize)]


def set_standardizer(policy: Any, observations: np.ndarray) -> bool:
    """Set every :class:`Standardize` of ``policy`` from ``observations`` (N, ...): per feature
    mean and std (a feature that never varies keeps std 1). False if the policy has none."""
    layers = _standardizers(policy)
    if not layers:
        return False
    x = np.asarray(observations, dtype=np.float64).reshape(len(observations), -1)
    mean, std = x.mean(0), x.std(0)
    std = np.where(std > 1e-6, std, 1.0)
    for layer in layers:
        layer.mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        layer.std.copy_(torch.as_tensor(std, dtype=torch.float32))
    return True


def deterministic_actions(policy: Any, obs: torch.Tensor) -> torch.Tensor:
    """The differentiable deterministic action of an SB3 policy, (N, A) before clipping: PPO's
    Gaussian mean (``ActorCriticPolicy``) or SAC's squashed mean (``SACPolicy``)."""
    if hasattr(policy, "actor"):  # SAC
        return policy.actor(obs, deterministic=True)
    features = policy.extract_features(obs, policy.pi_features_extractor)
    latent = policy.mlp_extractor.forward_actor(features)
    return policy.action_net(latent)


def transfer_weights(source: Any, target: Any, log_std: float | None) -> list[str]:
    """Copy ``source``'s policy weights into ``target``'s (both SB3 models), in place, and
    return what was copied. The same kind (PPO into PPO, SAC into SAC): every parameter and
    buffer, which must match in name and shape. A PPO-format policy (PPO, BC, DAgger) into SAC:
    the standardiser, the actor's hidden layers (``mlp_extractor.policy_net`` ->
    ``actor.latent_pi``) and its mean head (``action_net`` -> ``actor.mu``); SAC then squashes
    that mean through tanh, so the warm start is the source's policy up to tanh(a) against
    clip(a) (equal in sign, 0.76 for a saturated 1). ``log_std`` (if given) then sets the
    initial log std (PPO: the parameter; SAC: the log-std head's bias, weights zeroed; None
    keeps the source's, for a PPO-format source into SAC its log std as that bias).
    ``ValueError`` names the first mismatch."""
    src, dst = source.policy, target.policy
    copied: list[str] = []
    if hasattr(dst, "actor") and not hasattr(src, "actor"):
        pairs = [("mlp_extractor.policy_net.", "actor.latent_pi."), ("action_net.", "actor.mu."),
                 ("pi_features_extractor.", "actor.features_extractor."),
                 ("features_extractor.", "critic.features_extractor.")]
        want = dst.state_dict()
        new: dict[str, torch.Tensor] = {}
        for name, value in src.state_dict().items():
            for a, b in pairs:
                if name.startswith(a):
                    key = b + name[len(a):]
                    if key not in want or want[key].shape != value.shape:
                        raise ValueError(f"incompatible --init-from: its {name} {tuple(value.shape)} has no match "
                                         f"{key} in this SAC policy (same --net-arch and observation needed)")
                    new[key] = value
                    copied.append(f"{name} -> {key}")
        if not any(k.startswith("actor.latent_pi.") for k in new):
            raise ValueError("incompatible --init-from: its policy has no actor network to copy")
        dst.load_state_dict(new, strict=False)
        if "critic_target.features_extractor.mean" in want and "critic.features_extractor.mean" in new:
            dst.critic_target.load_state_dict(dst.critic.state_dict())
    else:
        if hasattr(dst, "actor") != hasattr(src, "actor"):
            raise ValueError("incompatible --init-from: a SAC model cannot start a PPO run")
        have, want = src.state_dict(), dst.state_dict()
        for name in want:
            if name not in have:
                raise ValueError(f"incompatible --init-from: it has no {name} (another network layout)")
            if have[name].shape != want[name].shape:
                raise ValueError(f"incompatible --init-from: its {name} has shape {tuple(have[name].shape)}, this "
                                 f"run's {tuple(want[name].shape)} (another observation, action or --net-arch)")
        dst.load_state_dict(have)
        copied = list(want)
    if log_std is None and hasattr(dst, "actor") and not hasattr(src, "actor"):
        log_std = src.log_std.detach().clone()  # keep the source's exploration (SAC: as its head's bias)
    if log_std is not None:
        set_log_std(dst, log_std)
    return copied


def set_log_std(policy: Any, log_std: float | torch.Tensor) -> None:
    """Set a policy's initial log std: PPO's ``log_std`` parameter; SAC's log-std head becomes
    state-independent at first (weights 0, bias ``log_std``), training may make it depend on
    the state again."""
    with torch.no_grad():
        if hasattr(policy, "actor"):
            head = getattr(policy.actor, "log_std", None)
            if not isinstance(head, nn.Linear):
                raise ValueError("this SAC policy has no log-std head to set (gSDE?)")
            head.weight.zero_()
            head.bias.copy_(torch.as_tensor(log_std, dtype=head.bias.dtype).expand_as(head.bias))
        else:
            policy.log_std.copy_(torch.as_tensor(log_std, dtype=policy.log_std.dtype).expand_as(policy.log_std))


class SplitMlp(nn.Module):
    """SB3's ``mlp_extractor`` for :class:`CentralCriticPolicy`: the actor's MLP reads the first
    ``actor_dim`` features only, the critic's all ``features_dim`` of them (the same hidden
    widths, ``net_arch`` a list or ``{"pi": [...], "vf": [...]}``)."""

    def __init__(self, actor_dim: int, features_dim: int, net_arch: Any, activation_fn: type[nn.Module]) -> None:
        super().__init__()
        if not 0 < actor_dim <= features_dim:
            raise ValueError(f"actor_dim must be in [1, {features_dim}], got {actor_dim}")
        pi = list(net_arch.get("pi", [])) if isinstance(net_arch, dict) else list(net_arch)
        vf = list(net_arch.get("vf", [])) if isinstance(net_arch, dict) else list(net_arch)

        def mlp(width_in: int, widths: list[int]) -> nn.Sequential:
            layers: list[nn.Module] = []
            for w in widths:
                layers += [nn.Linear(width_in, w), activation_fn()]
                width_in = w
            return nn.Sequential(*layers)

        self.actor_dim = actor_dim
        self.policy_net, self.value_net = mlp(actor_dim, pi), mlp(features_dim, vf)
        self.latent_dim_pi = pi[-1] if pi else actor_dim
        self.latent_dim_vf = vf[-1] if vf else features_dim

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return self.policy_net(features[:, : self.actor_dim])

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.value_net(features)


class CentralCriticPolicy(ActorCriticPolicy):
    """PPO's actor-critic with a centralised critic, MAPPO-style (Yu et al. 2022, "The
    Surprising Effectiveness of PPO in Cooperative Multi-Agent Games"): each agent's input is
    its own observation (the first ``actor_dim`` features) followed by the centralised state
    (:func:`tdoa_env.envs.interface.observe_with_state`); the critic reads both, the actor
    only its own observation, so execution stays decentralised (the actions do not depend on
    the state part: ``tests/test_benchmark.py`` checks it). One network for every agent
    (parameter sharing). Built on SB3's own class (its ``_build_mlp_extractor`` hook), so SB3
    saves, loads and trains it as any ``ActorCriticPolicy``; the features extractor must be
    the flattening default."""

    def __init__(self, *args: Any, actor_dim: int, **kwargs: Any) -> None:
        self.actor_dim = int(actor_dim)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = SplitMlp(  # type: ignore[assignment]  # SB3 duck-types it (latent dims, forward_*)
            self.actor_dim, self.features_dim, self.net_arch, self.activation_fn)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "actor_dim": self.actor_dim}
