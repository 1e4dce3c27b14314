"""TRPO with the corridor policies: sb3-contrib's ``TRPO`` on parameter-shared agent slots.

The paper's "PPO -> TRPO" ablation (Table V) trains the same hierarchical policy with a
trust-region step instead of PPO's clipped objective. sb3-contrib's TRPO runs unchanged:
it needs the policy's distribution from observations alone, which ``CorridorPolicy``
gives in closed form (``get_distribution``: the controller evaluated for every plan, so
the old / new KL is exact). What this subclass adds, without overriding ``train``:

* **active rows only**: the rollout buffer (``GroupedRolloutBuffer`` with ``active_index``)
  drops inactive agent slots from the policy step and from the critic regression, so
  they never enter advantage normalisation, the surrogate, the KL or the value loss;
* the corridor policies by short name (``TRPO("hier-gat", env)``).

``learning_rate`` is the critic's (TRPO steps the actor by line search); the paper's
critic learning rate 1e-3 is the default. A model loads with ``PPO.load`` or
``TRPO.load`` and predicts like any ``CorridorPolicy`` model.
"""

from __future__ import annotations

from typing import Any, ClassVar

from sb3_contrib import TRPO as ContribTRPO
from stable_baselines3.common.policies import BasePolicy

from sb3_corridor.algos.buffers import GroupedRolloutBuffer
from sb3_corridor.envs.vec import slots_per_env
from sb3_corridor.policies import POLICY_ALIASES


class TRPO(ContribTRPO):
    """sb3-contrib TRPO restricted to active agent slots, with the corridor policies.

    :param active_index: observation column of the slot's ``active`` flag
    :param group_size: agent slots per env copy (``None``: read from the env)
    :param kwargs: everything sb3-contrib's ``TRPO`` takes
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        **ContribTRPO.policy_aliases,
        **POLICY_ALIASES,
    }

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: Any,
        learning_rate: float = 1e-3,
        n_steps: int = 128,
        batch_size: int = 512,
        gae_lambda: float = 0.95,
        target_kl: float = 0.01,
        active_index: int = 0,
        group_size: int | None = None,
        **kwargs: Any,
    ) -> None:
        self.active_index = active_index
        group = group_size if group_size is not None else slots_per_env(env)
        kwargs.setdefault("rollout_buffer_class", GroupedRolloutBuffer)
        kwargs.setdefault(
            "rollout_buffer_kwargs", {"group_size": group, "active_index": active_index}
        )
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            gae_lambda=gae_lambda,
            target_kl=target_kl,
            **kwargs,
        )
