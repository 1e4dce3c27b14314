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

from typing import ClassVar

import torch
from torch.distributions import Categorical, Distribution, Normal, kl_divergence, register_kl


def _inverse_cdf(probs: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """(B,) the first category whose cumulative probability exceeds ``u`` (B,) (clamped:
    rounding of the sum), i.e. a draw of each row's categorical from its number."""
    index = (probs.cumsum(-1) <= u.to(probs.dtype)[:, None]).sum(-1)
    return index.clamp(max=probs.shape[-1] - 1)


class HybridDistribution:
    """Categorical (decision steps only) x categorical x diagonal Gaussian.

    :param strategy_logits: (B, S) or ``None`` for a purely continuous action
    :param corridor_logits: (B, L) or ``None``
    :param decision: (B,) bool, True where the planner decides this step
    :param held: (B, 2) held [strategy, corridor] used where ``decision`` is False
    :param corridor_acts: (B,) bool or ``None``: credit the corridor lane only where it
        acts (``CorridorPolicy``'s ``corridor_credit: effect``): on the rows of this mask
        whose strategy is one of ``acting_strategies``. Elsewhere the drawn lane changes
        nothing the env does, so its log-probability is left out of the row's (its
        policy gradient there has expectation 0: pure noise) and so is its entropy
        (which there only pulls the head to uniform); the entropy counted is the
        corridor's times the probability that the drawn strategy acts. ``None``: every
        decision row, as models saved before it
    :param acting_strategies: the strategy indices under which the corridor acts
    :param corridor_open: (B,) bool or ``None``: decision rows whose corridor lane is drawn
        (the env's ``corridor_commit`` holds it elsewhere: those rows keep the held lane,
        and neither its log-probability nor its entropy counts). ``None``: every decision
        row draws
    :param corridor_separate: leave the corridor lane out of :meth:`log_prob` and
        :meth:`entropy` altogether: an update of its own credits it (``corridor_update:
        option``, ``algos.options``), through :meth:`corridor_drawn` and ``corridor``
    """

    def __init__(
        self,
        strategy_logits: torch.Tensor | None = None,
        corridor_logits: torch.Tensor | None = None,
        decision: torch.Tensor | None = None,
        held: torch.Tensor | None = None,
        corridor_acts: torch.Tensor | None = None,
        acting_strategies: tuple[int, ...] = (),
        corridor_open: torch.Tensor | None = None,
        corridor_separate: bool = False,
    ) -> None:
        self.discrete = strategy_logits is not None
        self.corridor_separate = corridor_separate
        self.corridor_acts = corridor_acts
        self.corridor_open = corridor_open
        self.acting_strategies = tuple(acting_strategies)
        if self.discrete:
            # argument validation off: on small batches it costs more than the sampling
            self.strategy = Categorical(logits=strategy_logits, validate_args=False)
            self.corridor = Categorical(logits=corridor_logits, validate_args=False)
            self.decision = decision.bool()
            self.held = held.round().long()
        self.gaussian: Normal | None = None

    # -- stage 1: the plan (before the controller runs) ---------------------------------
    def plan(
        self,
        deterministic: bool,
        corridor_group: torch.Tensor | None = None,
        strategy_uniform: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, 2) long [strategy, corridor]: sampled / argmax where deciding, else held.

        ``corridor_group`` (B,) long: rows of one group draw their corridor lane with one
        shared uniform number (inverse-CDF sampling), so rows whose corridor logits are
        equal (the CVs of one env step: the corridor head reads the global graph) choose
        the same lane. ``strategy_uniform`` (B,) in [0, 1): each row's strategy is the
        inverse CDF of its categorical at that number (``CorridorPolicy``'s
        ``strategy_noise: episode``: one number per env copy and episode). Each row's
        marginal is still its own categorical, so log-probabilities, entropy and the
        argmax are unchanged. ``None``: independent draws per row."""
        if deterministic:
            new = torch.stack([self.strategy.logits.argmax(-1), self.corridor.logits.argmax(-1)], 1)
        else:
            strategy = (
                self.strategy.sample()
                if strategy_uniform is None
                else _inverse_cdf(self.strategy.probs, strategy_uniform)
            )
            new = torch.stack([strategy, self._sample_corridor(corridor_group)], 1)
        if self.corridor_open is not None:  # a held corridor lane stays (corridor_commit)
            new[:, 1] = torch.where(self.corridor_open, new[:, 1], self.held[:, 1])
        return torch.where(self.decision[:, None], new, self.held)

    def _sample_corridor(self, group: torch.Tensor | None) -> torch.Tensor:
        """(B,) corridor lanes, one uniform number per ``group`` (see :meth:`plan`)."""
        if group is None:
            return self.corridor.sample()
        probs = self.corridor.probs
        u = torch.rand(int(group.max()) + 1, device=probs.device, dtype=probs.dtype)[group]
        return _inverse_cdf(probs, u)

    def plan_from_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """The plan stored in a batch of actions (B, 2 + C): its first two entries."""
        return actions[:, :2].round().long()

    # -- stage 2: the continuous part ----------------------------------------------------
    def set_control(self, mean: torch.Tensor, log_std: torch.Tensor) -> HybridDistribution:
        """Attach the controller's Gaussian (mean (B, C), log_std (C,); C = 2 or 3 with a
        lateral command)."""
        self.gaussian = Normal(mean, log_std.exp().expand_as(mean), validate_args=False)
        return self

    def control(self, deterministic: bool) -> torch.Tensor:
        return self.gaussian.mean if deterministic else self.gaussian.rsample()

    # -- probabilities ---------------------------------------------------------------
    def log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """(B,) log-probability of full actions (categorical part on decision steps only)."""
        width = self.gaussian.mean.shape[-1]  # accel, lane [, lateral offset]
        logp = self.gaussian.log_prob(actions[:, -width:]).sum(-1)
        if self.discrete:
            plan = self.plan_from_actions(actions)
            s = plan[:, 0].clamp(0, self.strategy.logits.shape[-1] - 1)
            cat = self.strategy.log_prob(s)
            if not self.corridor_separate:
                corridor = self.corridor.log_prob(self.corridor_lane(actions))
                counts = self.corridor_drawn(actions)
                cat = cat + torch.where(counts, corridor, torch.zeros_like(corridor))
            logp = logp + torch.where(self.decision, cat, torch.zeros_like(cat))
        return logp

    def corridor_lane(self, actions: torch.Tensor) -> torch.Tensor:
        """(B,) the corridor lane stored in a batch of actions, as an index of the head."""
        return self.plan_from_actions(actions)[:, 1].clamp(0, self.corridor.logits.shape[-1] - 1)

    def corridor_drawn(self, actions: torch.Tensor) -> torch.Tensor:
        """(B,) bool: the rows whose corridor lane was drawn and counts (a decision step,
        the lane not held by ``corridor_commit``, and with ``corridor_acts`` a CV the drawn
        strategy makes act on it)."""
        counts = self.decision & self._corridor_counts()
        if self.corridor_acts is not None:
            s = self.plan_from_actions(actions)[:, 0]
            counts = counts & torch.isin(s, self._acting(s.device))
        return counts

    def _corridor_counts(self) -> torch.Tensor:
        """(B,) rows whose corridor draw can count: open, and where it acts on the lane."""
        out = torch.ones_like(self.decision)
        if self.corridor_open is not None:
            out = out & self.corridor_open
        if self.corridor_acts is not None:
            out = out & self.corridor_acts
        return out

    def _acting(self, device: torch.device) -> torch.Tensor:
        return torch.tensor(self.acting_strategies, dtype=torch.long, device=device)

    def entropy(self) -> torch.Tensor:
        """(B,) exact entropy (categorical part on decision steps only)."""
        ent = self.gaussian.entropy().sum(-1)
        if self.discrete:
            cat = self.strategy.entropy()
            if not self.corridor_separate:  # else the option update has its own entropy
                corridor = self.corridor.entropy() * self._corridor_counts().to(cat.dtype)
                if self.corridor_acts is not None:
                    corridor = corridor * self.strategy.probs[:, self._acting(cat.device)].sum(-1)
                cat = cat + corridor
            ent = ent + torch.where(self.decision, cat, torch.zeros_like(cat))
        return ent


IMPOSSIBLE = -1e9  # log-probability of a plan that cannot be taken (exp() == 0 exactly)


class _JointPlanGaussian(Distribution):
    """torch ``Distribution`` of (plan index p, control u): pi(p) N(u; mu_p, sigma).

    ``plan_logp`` (B, P) are log-probabilities over the P plans (on non-decision steps 0 at
    the held plan and ``IMPOSSIBLE`` elsewhere, finite so that no NaN reaches a gradient);
    ``means`` (B, P, 2) the controller's mean for every plan; ``std`` (2,) the
    state-independent standard deviation. P = 1 for flat policies.
    """

    arg_constraints: ClassVar[dict] = {}

    def __init__(self, plan_logp: torch.Tensor, means: torch.Tensor, std: torch.Tensor) -> None:
        self.plan_logp, self.means, self.std = plan_logp, means, std
        super().__init__(batch_shape=plan_logp.shape[:1], validate_args=False)

    def gaussian(self) -> Normal:
        return Normal(self.means, self.std.expand_as(self.means), validate_args=False)


@register_kl(_JointPlanGaussian, _JointPlanGaussian)
def _kl_joint(p: _JointPlanGaussian, q: _JointPlanGaussian) -> torch.Tensor:
    """Exact KL: KL(pi_p || pi_q) + sum_plan pi_p(plan) KL(N_p(plan) || N_q(plan))."""
    prob = p.plan_logp.exp()
    plan_kl = (prob * (p.plan_logp - q.plan_logp)).sum(-1)
    gauss_kl = kl_divergence(p.gaussian(), q.gaussian()).sum(-1)  # (B, P)
    return plan_kl + (prob * gauss_kl).sum(-1)


class JointPlanDistribution:
    """The hierarchical policy's action distribution in closed form, for TRPO.

    :class:`HybridDistribution` samples the plan first and runs the controller on the
    sample, so its Gaussian exists only after sampling. sb3-contrib's TRPO needs a
    distribution from observations alone, for log-probabilities of stored actions and the
    KL between the old and the new policy. This one evaluates the controller for *every*
    plan (strategies x corridor lanes; the controller's graph embedding is computed once,
    only its small head runs per plan), which makes the KL exact:
    ``KL = KL(plan) + E_plan[KL(control | plan)]``. On non-decision steps the plan is the
    held one with probability 1, as in :class:`HybridDistribution`, whose log-probability
    and entropy it reproduces.

    :param plan_logp: (B, P) log-probabilities of the P = S x L plans (index s * L + c)
    :param means: (B, P, C) controller means per plan (C = 2, or 3 with a lateral command)
    :param log_std: (C,) log standard deviation
    :param n_lanes: L (0 for a flat policy: P = 1, no plan in the action)
    :param held_index: (B,) plan index held on non-decision steps (``None``: flat policy)
    :param decision: (B,) bool, True on the planner's decision steps
    """

    def __init__(
        self,
        plan_logp: torch.Tensor,
        means: torch.Tensor,
        log_std: torch.Tensor,
        n_lanes: int = 0,
        held_index: torch.Tensor | None = None,
        decision: torch.Tensor | None = None,
    ) -> None:
        self.distribution = _JointPlanGaussian(plan_logp, means, log_std.exp())
        self.n_lanes, self.held_index, self.decision = n_lanes, held_index, decision

    def _plan_index(self, actions: torch.Tensor) -> torch.Tensor:
        if not self.n_lanes:
            return torch.zeros(actions.shape[0], dtype=torch.long, device=actions.device)
        plan = actions[:, :2].round().long()
        idx = plan[:, 0] * self.n_lanes + plan[:, 1]
        # off decision steps the plan is the held one whatever the action says
        return torch.where(self.decision, idx, self.held_index)

    def log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """(B,) log-probability of full actions."""
        d = self.distribution
        idx = self._plan_index(actions).clamp(0, d.plan_logp.shape[1] - 1)
        mean = d.means[torch.arange(actions.shape[0]), idx]
        control = actions[:, -mean.shape[-1] :]
        logp = Normal(mean, d.std.expand_as(mean), validate_args=False).log_prob(control)
        return d.plan_logp.gather(1, idx[:, None])[:, 0] + logp.sum(-1)

    def entropy(self) -> torch.Tensor:
        """(B,) exact entropy: H(plan) + H(Gaussian) (its std does not depend on the plan)."""
        d = self.distribution
        plan_h = -(d.plan_logp.exp() * d.plan_logp).sum(-1)
        gauss_h = Normal(d.means[:, 0], d.std.expand_as(d.means[:, 0])).entropy().sum(-1)
        return plan_h + gauss_h

    def get_actions(self, deterministic: bool = False) -> torch.Tensor:
        """Sample (or take the mode of) plan then control, as full actions."""
        d = self.distribution
        if deterministic:
            idx = d.plan_logp.argmax(-1)
        else:
            idx = Categorical(logits=d.plan_logp, validate_args=False).sample()
        mean = d.means[torch.arange(idx.shape[0]), idx]
        control = mean if deterministic else mean + d.std * torch.randn_like(mean)
        if not self.n_lanes:
            return control
        plan = torch.stack([idx // self.n_lanes, idx % self.n_lanes], 1).to(control.dtype)
        return torch.cat([plan, control], 1)
