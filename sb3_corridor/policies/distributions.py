"""The hybrid action distribution of the hierarchical policy.

SB3 has no hybrid (discrete + continuous) distribution, so the action is encoded in a
``Box`` (``envs.actions``): [strategy, corridor lane, acceleration, lane command]. This
distribution is the product of

* two categoricals (strategy over 4, corridor lane over ``lanes``) that are **sampled only
  on planner decision steps**; on other steps the held values (from the observation) are
  used deterministically, and their log-probability and entropy contribute 0;
* a diagonal Gaussian over [acceleration, lane command] whose mean comes from the
  controller (``4 tanh(.)``, ``tanh(.)``) and whose std is a state-independent parameter.
  Samples are *not* squashed: like SB3's default for Box actions, the env receives them
  clipped to the Box bounds while log-probabilities are those of the unclipped sample
  (PPO stores the unclipped action), so log-prob and entropy are exact.

The categorical entries are exact integers written as floats: clipping to [0, 3] /
[0, lanes - 1] never changes them, and :meth:`HybridDistribution.log_prob` rounds the
stored value back to an index.
"""

from __future__ import annotations

import torch
from torch.distributions import Categorical, Normal


class HybridDistribution:
    """Categorical (decision steps only) x categorical x diagonal Gaussian.

    :param strategy_logits: (B, S) or ``None`` for a purely continuous action
    :param corridor_logits: (B, L) or ``None``
    :param decision: (B,) bool, True where the planner decides this step
    :param held: (B, 2) held [strategy, corridor] used where ``decision`` is False
    """

    def __init__(
        self,
        strategy_logits: torch.Tensor | None = None,
        corridor_logits: torch.Tensor | None = None,
        decision: torch.Tensor | None = None,
        held: torch.Tensor | None = None,
    ) -> None:
        self.discrete = strategy_logits is not None
        if self.discrete:
            # argument validation off: on small batches it costs more than the sampling
            self.strategy = Categorical(logits=strategy_logits, validate_args=False)
            self.corridor = Categorical(logits=corridor_logits, validate_args=False)
            self.decision = decision.bool()
            self.held = held.round().long()
        self.gaussian: Normal | None = None

    # -- stage 1: the plan (before the controller runs) ---------------------------------
    def plan(self, deterministic: bool) -> torch.Tensor:
        """(B, 2) long [strategy, corridor]: sampled / argmax where deciding, else held."""
        if deterministic:
            new = torch.stack([self.strategy.logits.argmax(-1), self.corridor.logits.argmax(-1)], 1)
        else:
            new = torch.stack([self.strategy.sample(), self.corridor.sample()], 1)
        return torch.where(self.decision[:, None], new, self.held)

    def plan_from_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """The plan stored in a batch of actions (B, 4)."""
        return actions[:, :2].round().long()

    # -- stage 2: the continuous part ----------------------------------------------------
    def set_control(self, mean: torch.Tensor, log_std: torch.Tensor) -> HybridDistribution:
        """Attach the controller's Gaussian (mean (B, 2), log_std (2,))."""
        self.gaussian = Normal(mean, log_std.exp().expand_as(mean), validate_args=False)
        return self

    def control(self, deterministic: bool) -> torch.Tensor:
        return self.gaussian.mean if deterministic else self.gaussian.rsample()

    # -- probabilities ---------------------------------------------------------------
    def log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """(B,) log-probability of full actions (categorical part on decision steps only)."""
        logp = self.gaussian.log_prob(actions[:, -2:]).sum(-1)
        if self.discrete:
            plan = self.plan_from_actions(actions)
            s = plan[:, 0].clamp(0, self.strategy.logits.shape[-1] - 1)
            c = plan[:, 1].clamp(0, self.corridor.logits.shape[-1] - 1)
            cat = self.strategy.log_prob(s) + self.corridor.log_prob(c)
            logp = logp + torch.where(self.decision, cat, torch.zeros_like(cat))
        return logp

    def entropy(self) -> torch.Tensor:
        """(B,) exact entropy (categorical part on decision steps only)."""
        ent = self.gaussian.entropy().sum(-1)
        if self.discrete:
            cat = self.strategy.entropy() + self.corridor.entropy()
            ent = ent + torch.where(self.decision, cat, torch.zeros_like(cat))
        return ent
