"""Pieces of an actor-critic update that MAPPO and MAAC share.

Both policies keep two optimizer param groups, actor then critic (``lr_scale`` each), a
``value_norm`` and critics that return 0 for inactive slots. This mixin holds the value
loss (Huber or squared error, in normalised units, optionally clipped around the old
value) and the gradient clipping (each group to ``max_grad_norm``, or one joint clip),
as the MAPPO reference (marlbenchmark/on-policy ``r_mappo.py``) does them. SB3's PPO
and sb3-contrib's RecurrentPPO do neither (one joint clip, raw-unit MSE), which is why
their ``train`` is replaced rather than configured.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.utils import explained_variance

VALUE_LOSSES = ("huber", "mse")


class ActorCriticUpdates:
    """Mixin for algorithms with ``policy.optimizer`` = [actor group, critic group].

    Set by the algorithm's ``__init__`` through :meth:`_init_updates`.
    """

    max_grad_norm: float
    policy: th.nn.Module
    active_index: int

    def _init_updates(self, separate_grad_clip: bool, value_loss: str, huber_delta: float) -> None:
        if value_loss not in VALUE_LOSSES:
            raise ValueError(f"value_loss must be one of {VALUE_LOSSES}, got {value_loss!r}")
        if not huber_delta > 0:
            raise ValueError(f"huber_delta must be > 0, got {huber_delta!r}")
        self.separate_grad_clip = bool(separate_grad_clip)
        self.value_loss = value_loss
        self.huber_delta = float(huber_delta)

    def _begin_update(self) -> tuple[float, float | None, float, np.ndarray]:
        """Start one update: training mode, learning rates, value normalisation updated
        from the valued rows' returns (active, and exited ones on the team reward: see
        ``policy.valued``). Returns (clip range, value clip range or None, explained
        variance of those rows, active mask of the buffer's rows)."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        progress = self._current_progress_remaining
        clip_range = self.clip_range(progress)
        clip_vf = None if self.clip_range_vf is None else self.clip_range_vf(progress)
        buf = self.rollout_buffer
        # (steps, envs) before the buffer's first get(), (rows, 1) after it
        active = buf.observations[..., self.active_index] > 0.5
        valued = active
        if hasattr(self.policy, "valued"):  # + exited slots on the team reward, if any
            obs = th.as_tensor(buf.observations.reshape(-1, buf.observations.shape[-1]))
            valued = self.policy.valued(obs).numpy().reshape(active.shape)
        returns = buf.returns.reshape(active.shape)[valued]
        self.policy.value_norm.update(th.as_tensor(returns))
        values = buf.values.reshape(active.shape)[valued]
        return clip_range, clip_vf, explained_variance(values, returns), active

    def _value_error(self, value: th.Tensor, target: th.Tensor) -> th.Tensor:
        """Per-row value loss (Huber or squared error) in normalised units."""
        if self.value_loss == "mse":
            return (value - target).square()
        return th.nn.functional.huber_loss(value, target, reduction="none", delta=self.huber_delta)

    def _value_loss(
        self,
        values: th.Tensor,
        returns: th.Tensor,
        old_values: th.Tensor,
        clip_vf: float | None,
    ) -> th.Tensor:
        """Mean value loss of active rows, normalised by ``policy.value_norm``; with
        ``clip_vf`` the reference's ``max(loss(V), loss(V_old + clip(V - V_old)))``."""
        norm = self.policy.value_norm
        v_n, ret_n = norm.normalize(values), norm.normalize(returns)
        if clip_vf is None:
            return self._value_error(v_n, ret_n).mean()
        old_n = norm.normalize(old_values)
        v_clip = old_n + th.clamp(v_n - old_n, -clip_vf, clip_vf)
        return th.max(self._value_error(v_n, ret_n), self._value_error(v_clip, ret_n)).mean()

    def _clip_gradients(self) -> dict[str, float]:
        """Clip the actor's and the critic's gradients (each, or jointly); their norms. A
        third group (the corridor head's own learning rate) is clipped with the actor."""
        actor, critic, *rest = (g["params"] for g in self.policy.optimizer.param_groups)
        actor = [*actor, *(p for group in rest for p in group)]
        if not self.separate_grad_clip:
            total = float(th.nn.utils.clip_grad_norm_([*actor, *critic], self.max_grad_norm))
            return {"actor": total, "critic": total}
        return {
            "actor": float(th.nn.utils.clip_grad_norm_(actor, self.max_grad_norm)),
            "critic": float(th.nn.utils.clip_grad_norm_(critic, self.max_grad_norm)),
        }
