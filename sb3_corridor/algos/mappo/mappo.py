"""MAPPO: SB3's PPO with the MAPPO recipe (Yu et al. 2022) for parameter-shared agents.

One vector entry per agent slot (``envs.vec``), a shared team reward and a centralized
critic inside the policy (``CorridorPolicy``). On top of PPO this class adds (overriding
``_update_learning_rate``, ``train`` and, for speed only, ``collect_rollouts``):

* **active masks**: slots whose observation ``active`` flag (column ``active_index``) is 0
  hold no CV; they never enter advantage normalisation, the losses or the statistics
  (their GAE terms are computed but masked out), and the policy does not evaluate them;
  with the env's ``exited_slots: team`` the slots of CVs that have left are paid the
  team reward to the episode's end, and the critic is trained on them too (the
  reference's dead agents, ``policy.valued``), the actor is not;
* **value normalisation**: the critic predicts normalised values; the running mean / var
  of the returns (``policy.value_norm``) is updated each iteration from the active
  returns, and the value loss is taken in normalised units;
* **value clipping** as in the MAPPO reference: ``max((V - R)^2, (V_clip - R)^2)`` with
  ``V_clip = V_old + clip(V - V_old, ±clip_range_vf)``, in normalised units;
* **separate learning rates**: actor ``learning_rate``, critic ``critic_learning_rate``
  (optimizer param groups scaled by ``lr_scale``);
* **separate gradient clipping**: ``max_grad_norm`` is applied to the actor's and the
  critic's parameter groups each (the reference's ``r_mappo.py``), so a large critic
  gradient does not shrink the actor's step (``separate_grad_clip=False``: one clip over
  both, as models trained before);
* **Huber value loss** (the reference's ``use_huber_loss``, delta 10, in normalised
  units; ``value_loss="mse"``: the squared error, as before);
* **grouped minibatches** (``rollout_buffer_class``): the slots of one env step stay in
  one minibatch, so the planner and the critic run once per env step in the update too;
* **corridor options** (a policy with ``corridor_update: option``): the corridor draws are
  credited with the team's return to the episode's end (``algos.options``), in a loss of
  their own added once per epoch: PPO clip ``option_clip_range`` against the
  log-probability each was drawn with, advantage normalised over the completed options
  against the policy's ``option_value`` head (coefficient ``option_vf_coef``), entropy
  coefficient ``option_ent_coef``;
* **platoon exploration** (a policy with ``strategy_noise: episode``): during rollouts
  the CVs of an env copy draw their strategies with one uniform number per episode
  (``algos.exploration``), so whole-platoon yields are in the rollout.

Defaults are the paper's (Appendix A): GAE λ 0.95, γ 0.99, clip 0.2, value clip 0.2,
entropy 0.01, grad-norm 0.5, 10 epochs, actor lr 3e-4, critic lr 1e-3. Log keys are SB3's
(plus ``train/actor_grad_norm`` and ``train/critic_grad_norm``, before clipping).
A MAPPO model is a PPO model: ``PPO.load`` reads it and ``predict`` works. To continue
training use ``MAPPO.load``: it restores the learning rates, the value normalisation and
the loss choices; SB3's ``PPO.train`` knows none of them.

Per-slot episode ends need nothing here: the env pays each slot until its CV's exit
step and the policy's value of an inactive slot is exactly 0, so SB3's GAE ends the
slot's return at its exit (``policies.corridor_policy``). With ``exited_slots: team`` the
exited slot's return runs to the episode's end instead, bootstrapped by the critic.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.policies import BasePolicy

from sb3_corridor.algos.buffers import GroupedRolloutBuffer
from sb3_corridor.algos.exploration import EpisodeUniforms
from sb3_corridor.algos.options import OptionBuffer
from sb3_corridor.algos.updates import ActorCriticUpdates
from sb3_corridor.envs.vec import slots_per_env
from sb3_corridor.policies import POLICY_ALIASES, CorridorPolicy
from sb3_corridor.threads import intended as intended_threads


@contextlib.contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    """Run the block on ``n`` torch threads, then restore the count it had, or the one the
    shared thread default decided meanwhile (``threads.intended``: the ``ThreadShare``
    callback re-counts at the rollout's end, inside this block)."""
    before = th.get_num_threads()
    if n != before:
        th.set_num_threads(n)
    try:
        yield
    finally:
        after = intended_threads(before)
        if th.get_num_threads() != after:
            th.set_num_threads(after)


OPTION_OBJECTIVES = ("clip", "value")  # MAPPO's option_objective


class MAPPO(ActorCriticUpdates, PPO):
    """PPO + active masks, value normalisation, value clipping and a critic learning rate.

    :param critic_learning_rate: critic learning rate (its ratio to ``learning_rate`` is
        kept when ``learning_rate`` is a schedule)
    :param separate_grad_clip: clip the actor's and critic's gradients each to
        ``max_grad_norm`` (``False``: one joint clip)
    :param value_loss: ``huber`` (delta ``huber_delta``) or ``mse``, in normalised units
    :param huber_delta: the Huber loss's delta
    :param active_index: observation column holding the slot's ``active`` flag
    :param group_size: agent slots per env copy; minibatches keep them together
        (``GroupedRolloutBuffer``) so the planner and critic run once per env step.
        ``None``: read from the env (``CorridorVecEnv.slots_per_env``), else 1
    :param rollout_threads: torch threads while collecting rollouts (``None``: leave
        torch's setting); the update runs on torch's setting
    :param option_gamma: per-step discount of a corridor option's team return (``None``:
        ``gamma``); only with a policy's ``corridor_update: option``, as the next four
    :param option_clip_range: the option loss's PPO clip
    :param option_ent_coef: the corridor head's entropy coefficient
    :param option_vf_coef: the ``option_value`` head's loss coefficient
    :param option_buffer_size: completed options the loss reads (the latest ones)
    :param option_min: completed options before the loss starts (>= 2: the advantage is
        normalised over them)
    :param option_objective: ``clip`` (default): the corridor head is a policy, trained by
        the clipped surrogate on the options' advantages. ``value``: it is the options'
        value per lane, a contextual bandit's (h-DQN's meta-controller, on Monte-Carlo
        returns): ``option_temperature`` x the drawn lane's raw logit is regressed on the
        option's normalised return, every completed option in the buffer each epoch (no
        clip: a regression stays valid for options drawn several updates ago), so the
        draws are the softmax of the values over the temperature. Where the PPO clip lets
        an option pull the head by ~0.2 in log-probability before it stops, the
        regression fits each (context, lane) cell to its returns
    :param option_temperature: ``value``: the softmax temperature, in units of the
        returns' standard deviation over the buffer (0.25: a lane one deviation better
        is drawn ~55 times as often)
    :param kwargs: everything ``PPO`` takes
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        **PPO.policy_aliases,
        **POLICY_ALIASES,
    }

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: Any,
        learning_rate: float = 3e-4,
        critic_learning_rate: float = 1e-3,
        n_steps: int = 128,
        batch_size: int = 512,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float = 0.2,
        clip_range_vf: float | None = 0.2,
        ent_coef: float = 0.01,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        separate_grad_clip: bool = True,
        value_loss: str = "huber",
        huber_delta: float = 10.0,
        active_index: int = 0,
        group_size: int | None = None,
        rollout_threads: int | None = 1,
        option_gamma: float | None = None,
        option_clip_range: float = 0.2,
        option_ent_coef: float = 0.01,
        option_vf_coef: float = 0.5,
        option_buffer_size: int = 16,
        option_min: int = 4,
        option_objective: str = "clip",
        option_temperature: float = 0.25,
        policy_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        cls = self.policy_aliases.get(policy, policy) if isinstance(policy, str) else policy
        if not (isinstance(cls, type) and issubclass(cls, CorridorPolicy)):
            raise TypeError(
                "MAPPO needs a CorridorPolicy (value_norm, critic param group); choose from "
                f"{list(POLICY_ALIASES)}, got {policy!r}"
            )
        group = group_size if group_size is not None else slots_per_env(env)
        if group > 1 and "rollout_buffer_class" not in kwargs:
            kwargs["rollout_buffer_class"] = GroupedRolloutBuffer
            kwargs["rollout_buffer_kwargs"] = {"group_size": group}
        lr0 = learning_rate if isinstance(learning_rate, float) else learning_rate(1.0)
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("critic_lr_scale", critic_learning_rate / lr0)
        self._init_updates(separate_grad_clip, value_loss, huber_delta)
        self.critic_learning_rate = critic_learning_rate
        self.active_index = active_index
        if rollout_threads is not None and rollout_threads < 1:
            raise ValueError(f"rollout_threads must be >= 1 or None, got {rollout_threads!r}")
        self.rollout_threads = rollout_threads
        if not 2 <= option_min <= option_buffer_size:
            raise ValueError(
                f"option_min must be in [2, option_buffer_size={option_buffer_size}], got "
                f"{option_min!r}"
            )
        if option_gamma is not None and not 0.0 < option_gamma <= 1.0:
            raise ValueError(f"option_gamma must be in (0, 1] or None, got {option_gamma!r}")
        if not option_clip_range > 0:
            raise ValueError(f"option_clip_range must be > 0, got {option_clip_range!r}")
        self.option_gamma = option_gamma
        self.option_clip_range = float(option_clip_range)
        self.option_ent_coef = float(option_ent_coef)
        self.option_vf_coef = float(option_vf_coef)
        self.option_buffer_size = int(option_buffer_size)
        self.option_min = int(option_min)
        if option_objective not in OPTION_OBJECTIVES:
            raise ValueError(
                f"option_objective must be one of {', '.join(OPTION_OBJECTIVES)}, got "
                f"{option_objective!r}"
            )
        if not option_temperature > 0:
            raise ValueError(f"option_temperature must be > 0, got {option_temperature!r}")
        self.option_objective = option_objective
        self.option_temperature = float(option_temperature)
        self._options: OptionBuffer | None = None
        self._strategy_uniforms: EpisodeUniforms | None = None
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            policy_kwargs=policy_kwargs,
            **kwargs,
        )

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """SB3's, with two changes that leave the rollout as it was (and, with a policy's
        ``strategy_noise: episode``, the episodes' numbers its strategies are drawn with,
        ``algos.exploration``):

        * on at most ``rollout_threads`` torch threads: the rollout's policy calls (one env
          step's slots at a time) are too small to gain from more, and lose to the
          threads' hand-offs (``benchmark train``); the update keeps every thread;
        * the critic does not run at every env step: the buffer's values are computed
          in one batched call once the rollout is complete (``GroupedRolloutBuffer
          .value_fn``), before GAE; the policy does not change during a rollout, so they
          are the values a per-step call would give.
        """
        threads = th.get_num_threads()
        defer = isinstance(rollout_buffer, GroupedRolloutBuffer)
        if defer:
            self.policy.defer_values = True
            rollout_buffer.value_fn = functools.partial(self._rollout_values, threads=threads)
        if getattr(self.policy, "strategy_noise", "independent") == "episode":
            if getattr(self, "_strategy_uniforms", None) is None:  # kept across rollouts
                group = getattr(rollout_buffer, "group_size", 1)
                self._strategy_uniforms = EpisodeUniforms(
                    env.num_envs, group, lambda: self._last_episode_starts
                )
            self.policy.strategy_uniforms = self._strategy_uniforms
        try:
            with _torch_threads(min(self.rollout_threads or threads, threads)):
                return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        finally:
            self.policy.strategy_uniforms = None
            if defer:
                self.policy.defer_values = False
                rollout_buffer.value_fn = None

    def _rollout_values(self, observations: np.ndarray, threads: int) -> np.ndarray:
        """The values of a rollout's observations (steps, envs, size), one batched call on
        the process's torch threads (``threads``, or the shared default's count decided at
        the rollout's end: a large batch, every thread helps)."""
        obs = th.as_tensor(observations.reshape(-1, observations.shape[-1]))
        with _torch_threads(intended_threads(threads)):
            values = self.policy.batched_values(obs)
        return values.numpy().reshape(observations.shape[:-1])

    def _exited_rows(self, obs: th.Tensor, active: th.Tensor) -> th.Tensor | None:
        """Rows of exited CVs the critic values (``exited_slots: team``), or ``None``."""
        valued = getattr(self.policy, "valued", None)
        if valued is None:
            return None
        exited = valued(obs) & ~active
        return exited if bool(exited.any()) else None

    def _excluded_save_params(self) -> list[str]:
        """SB3's, the option buffer and the episodes' numbers (rebuilt on load: not JSON,
        and a saved model must not need unpickling, ``algos.safe_load``)."""
        return [*super()._excluded_save_params(), "_options", "_strategy_uniforms"]

    @property
    def uses_options(self) -> bool:
        """The policy's corridor is trained as an option (``corridor_update: option``)."""
        return getattr(self.policy, "corridor_update", "joint") == "option"

    def _observe_options(self) -> None:
        """Follow this rollout's corridor draws (``algos.options``): the draws' rows and
        the log-probabilities they were drawn with (the policy has not changed since)."""
        buf = self.rollout_buffer
        if getattr(self, "_options", None) is None:
            group = getattr(buf, "group_size", 1)
            gamma = self.gamma if self.option_gamma is None else self.option_gamma
            self._options = OptionBuffer(group, gamma, self.option_buffer_size)
        steps, entries = buf.rewards.shape
        obs = th.as_tensor(buf.observations.reshape(steps * entries, -1), device=self.device)
        actions = th.as_tensor(buf.actions.reshape(steps * entries, -1), device=self.device)
        lanes = th.zeros(steps * entries, dtype=th.long, device=self.device)
        log_prob = th.zeros(steps * entries, device=self.device)
        with th.no_grad():
            draws, opened = self.policy.corridor_draws(obs, actions)
            rows = draws.nonzero()[:, 0]
            if rows.numel():
                lanes[rows] = actions[rows, 1].round().long().clamp(0, self.policy.n_lanes - 1)
                log_prob[rows] = self.policy.option_terms(obs[rows])[0].log_prob(lanes[rows])

        def grid(x: th.Tensor) -> np.ndarray:
            return x.cpu().numpy().reshape(steps, entries)

        active = buf.observations[..., self.active_index] > 0.5
        self._options.add_rollout(
            buf.observations, buf.rewards, buf.episode_starts, grid(draws), grid(lanes),
            grid(log_prob), grid(opened), active,
        )  # fmt: skip

    def _option_loss(self) -> tuple[th.Tensor, dict[str, float]] | None:
        """The corridor options' loss on the completed ones (``None`` before
        ``option_min`` of them), each option weighing 1 whatever its number of rows:
        clipped surrogate + value error - entropy bonus (``option_objective: clip``), or
        the lanes' values' squared error (``value``)."""
        options = self._options
        if options is None or len(options) < self.option_min:
            return None
        b = options.batch()
        dev = self.device
        idx = th.as_tensor(b.index, device=dev)
        n = len(b.returns)
        corridor, value_rows, logits = self.policy.option_terms(th.as_tensor(b.obs, device=dev))
        lanes = th.as_tensor(b.lanes, device=dev).long()
        log_prob = corridor.log_prob(lanes)
        entropy = corridor.entropy()
        weight = 1.0 / th.bincount(idx, minlength=n).to(log_prob.dtype)[idx]
        returns = th.as_tensor(b.returns, device=dev)
        target = (returns - returns.mean()) / (returns.std() + 1e-8)
        probs = corridor.probs.detach().mean(0)  # the head's mean of each lane on these rows
        stats = {
            **{f"corridor_p{k}": float(p) for k, p in enumerate(probs)},
            "corridor_entropy": float((entropy * weight).sum() / n),
            "option_return_mean": float(returns.mean()),
        }
        if self.option_objective == "value":  # the head's logits are the lanes' values
            q = self.option_temperature * logits.gather(1, lanes[:, None])[:, 0]
            loss = ((q - target[idx]).square() * weight).sum() / n
            return loss, {**stats, "option_value_loss": loss.item()}
        value = th.zeros(n, device=dev, dtype=log_prob.dtype).index_add(0, idx, value_rows * weight)
        adv = target - value.detach()
        adv = ((adv - adv.mean()) / (adv.std() + 1e-8))[idx]
        ratio = th.exp(log_prob - th.as_tensor(b.log_prob, device=dev))
        clip = self.option_clip_range
        surrogate = th.min(adv * ratio, adv * th.clamp(ratio, 1 - clip, 1 + clip))
        policy_loss = -(surrogate * weight).sum() / n
        value_loss = (value - target).square().mean()
        ent = (entropy * weight).sum() / n
        loss = policy_loss + self.option_vf_coef * value_loss - self.option_ent_coef * ent
        return loss, {
            **stats,
            "option_policy_loss": policy_loss.item(),
            "option_value_loss": value_loss.item(),
            "option_clip_fraction": float(((ratio - 1).abs() > clip).float().mean()),
        }

    def _update_learning_rate(self, optimizers) -> None:
        """Like SB3's, but each param group keeps its ``lr_scale`` (critic vs actor)."""
        lr = self.lr_schedule(self._current_progress_remaining)
        self.logger.record("train/learning_rate", lr)
        for opt in optimizers if isinstance(optimizers, list) else [optimizers]:
            for group in opt.param_groups:
                group["lr"] = lr * group.get("lr_scale", 1.0)

    def train(self) -> None:
        """One PPO update on the rollout buffer, restricted to active agent slots."""
        clip_range, clip_vf, explained_var, active_all = self._begin_update()
        buf, norm = self.rollout_buffer, self.policy.value_norm
        active_fraction = float(active_all.mean())

        entropy_losses, pg_losses, value_losses, clip_fractions = [], [], [], []
        approx_kl_divs: list[float] = []
        option_stats: list[dict[str, float]] = []
        if self.uses_options:
            self._observe_options()
        grad_norms: dict[str, list[float]] = {"actor": [], "critic": []}
        loss = th.zeros(())
        continue_training = True
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            option_due = self.uses_options  # once per epoch, with its first minibatch
            for data in buf.get(self.batch_size):
                active = data.observations[:, self.active_index] > 0.5
                if not active.any():
                    continue
                # inactive slots are masked out of every term: the policy does not see them
                values, log_prob, entropy = self.policy.evaluate_actions(
                    data.observations[active], data.actions[active]
                )
                values = values.flatten()
                returns, old_values = data.returns[active], data.old_values[active]
                exited = self._exited_rows(data.observations, active)
                if exited is not None:  # exited_slots: team: the critic learns their values
                    values = th.cat([values, self.policy.predict_values(
                        data.observations[exited]).flatten()])  # fmt: skip
                    returns = th.cat([returns, data.returns[exited]])
                    old_values = th.cat([old_values, data.old_values[exited]])
                adv = data.advantages[active]
                if self.normalize_advantage and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                old_log_prob = data.old_log_prob[active]
                ratio = th.exp(log_prob - old_log_prob)
                policy_loss = -th.min(
                    adv * ratio, adv * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                ).mean()
                pg_losses.append(policy_loss.item())
                clip_fractions.append(th.mean((th.abs(ratio - 1) > clip_range).float()).item())

                value_loss = self._value_loss(values, returns, old_values, clip_vf)
                value_losses.append(value_loss.item())
                entropy_loss = -th.mean(-log_prob) if entropy is None else -th.mean(entropy)
                entropy_losses.append(entropy_loss.item())
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                if option_due:
                    option_due = False
                    option = self._option_loss()
                    if option is not None:
                        loss = loss + option[0]
                        option_stats.append(option[1])

                with th.no_grad():
                    log_ratio = log_prob - old_log_prob
                    approx_kl = th.mean((th.exp(log_ratio) - 1) - log_ratio).item()
                    approx_kl_divs.append(approx_kl)
                if self.target_kl is not None and approx_kl > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(
                            f"Early stopping at step {epoch} due to reaching max kl: "
                            f"{approx_kl:.2f}"
                        )
                    break

                self.policy.optimizer.zero_grad()
                loss.backward()
                for name, norm_ in self._clip_gradients().items():
                    grad_norms[name].append(norm_)
                self.policy.optimizer.step()
            self._n_updates += 1
            if not continue_training:
                break

        self.logger.record("train/entropy_loss", np.mean(entropy_losses or [np.nan]))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses or [np.nan]))
        self.logger.record("train/value_loss", np.mean(value_losses or [np.nan]))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs or [np.nan]))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions or [np.nan]))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        self.logger.record("train/active_fraction", active_fraction)
        for name, values_ in grad_norms.items():
            self.logger.record(f"train/{name}_grad_norm", np.mean(values_ or [np.nan]))
        if self.uses_options:
            self.logger.record("train/option_completed", self._options.added)
            self.logger.record("train/option_dropped", self._options.dropped)
            for key in option_stats[0] if option_stats else ():
                self.logger.record(f"train/{key}", np.mean([s[key] for s in option_stats]))
        self.logger.record("train/value_norm_mean", float(norm.mean))
        self.logger.record("train/value_norm_std", float(norm.var.sqrt()))
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_vf is not None:
            self.logger.record("train/clip_range_vf", clip_vf)
