"""Warm start from a rule: behaviour cloning of the actor, Monte-Carlo fit of the critic.

On ``congested`` PPO from a random policy converges to ``throttle`` (every CV at full
acceleration): a rescue lane needs most CVs to hold a lateral move for seconds, which
per-step Gaussian noise on a shared team reward does not find
(``reports/findings.md``). Starting from the rule heuristic instead, RL has to find only
what the rule does badly. Neither SB3 nor sb3-contrib has a pretraining step for
``ActorCriticPolicy`` (the ``imitation`` package's BC trains SB3 policies, but not a
hierarchical policy whose plan must stay untouched, nor the critic), so it is written
here, on the policy's own pieces:

1. **collect**: the training vector env is rolled out for ``steps`` vector steps; each CV
   drives by the rule, the plan part of a hierarchical action is the policy's own
   deterministic plan (so the controller is cloned under the plans RL will sample);
2. **actor**: the controller's mean is fitted to the rule's commands (squared error per
   command, in units of its range, active rows, targets kept inside the tanh range), and
   the exploration noise is set to ``std`` (in the same units) for RL to start from; the
   planner is not trained (the rule has no plan);
3. **critic**: the value normaliser takes the slots' discounted returns of the rule's
   episodes, and the critic regresses them (normalised units), so that the first PPO
   advantages do not come from a random critic and undo the clone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecMonitor

from sb3_corridor.baselines import get_baseline
from sb3_corridor.progress import progress_bar
from sb3_corridor.sim.config import ConfigError, ScenarioConfig

TARGET_MARGIN = 0.999  # share of the tanh range a cloned command may reach (atanh: 3.8)


@dataclass(frozen=True)
class PretrainSettings:
    """``pretrain:`` of a run (yml or ``--pretrain RULE``).

    :param rule: a baseline with an action rule (``heuristic``, ``throttle``)
    :param steps: vector steps of rule rollouts collected
    :param epochs: passes over them for the actor and for the critic
    :param batch_size: rows per gradient step
    :param learning_rate: Adam step size of both fits
    :param std: exploration standard deviation RL starts from, as a share of each
        command's range (SB3's default 1.0 would drown the clone in noise)
    """

    rule: str = "heuristic"
    steps: int = 2000
    epochs: int = 5
    batch_size: int = 1024
    learning_rate: float = 1e-3
    std: float = 0.3

    @classmethod
    def from_any(cls, value: Any) -> PretrainSettings | None:
        """From ``None`` / ``false`` (no warm start), a rule name, or a mapping."""
        if value in (None, False, "none"):
            return None
        if isinstance(value, str):
            value = {"rule": value}
        if not isinstance(value, dict):
            raise ConfigError(f"pretrain: expected a rule name or a mapping, got {value!r}")
        unknown = set(value) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"pretrain: unknown field(s) {sorted(unknown)}")
        out = cls(**value)
        if not isinstance(out.rule, str):
            raise ConfigError(f"pretrain: rule must be a baseline name, got {out.rule!r}")
        _rule(out.rule)
        for name in ("steps", "epochs", "batch_size"):
            v = getattr(out, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ConfigError(f"pretrain: {name} must be an int >= 1, got {v!r}")
        for name in ("learning_rate", "std"):
            v = getattr(out, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
                raise ConfigError(f"pretrain: {name} must be a number > 0, got {v!r}")
        return out


def _rule(name: str):
    try:
        baseline = get_baseline(name)
    except (KeyError, ValueError):
        raise ConfigError(f"pretrain: unknown rule {name!r}") from None
    if baseline.act is None:
        raise ConfigError(f"pretrain: {name!r} sends no commands; choose a rule that acts")
    return baseline


def collect(model, settings: PretrainSettings, scenario: ScenarioConfig, progress: bool):
    """(obs (T, N, D), rule commands (T, N, C), rewards (T, N), dones (T, N)) of rule
    rollouts in ``model.env``; hierarchical actions carry the policy's own plan."""
    policy = model.policy
    # step under the monitor: rule episodes are not training episodes (monitor.csv);
    # learn() resets the monitor with the env
    env = model.env.venv if isinstance(model.env, VecMonitor) else model.env
    act = _rule(settings.rule).act
    plan_width = env.action_space.shape[0] - policy.control_dim
    obs = env.reset()
    frames: dict[str, list[np.ndarray]] = {"obs": [], "cmd": [], "rew": [], "done": []}
    for _ in progress_bar(range(settings.steps), desc="rule rollouts", enabled=progress):
        cmd = np.asarray(act(obs, policy.layout, scenario), dtype=np.float32)
        if cmd.shape[1] != policy.control_dim:
            raise ConfigError(
                f"pretrain: rule {settings.rule!r} sends {cmd.shape[1]} commands, the policy "
                f"{policy.control_dim}; use the action mode the rule acts in"
            )
        action = cmd
        if plan_width:
            with torch.no_grad():
                dist, _ = policy._actor(torch.as_tensor(obs))
                plan = dist.plan(deterministic=True).numpy().astype(np.float32)
            action = np.concatenate([plan, cmd], axis=1)
        nxt, rew, done, _ = env.step(action)
        frames["obs"].append(obs)
        frames["cmd"].append(cmd)
        frames["rew"].append(rew)
        frames["done"].append(done)
        obs = nxt
    model._last_obs = None  # learn() starts from a fresh reset
    return tuple(np.stack(frames[k]) for k in ("obs", "cmd", "rew", "done"))


def discounted_returns(rewards: np.ndarray, dones: np.ndarray, gamma: float) -> np.ndarray:
    """Per-entry discounted returns (T, N); the episode ends at ``dones``; the last steps
    bootstrap 0 (the caller drops them)."""
    out = np.zeros_like(rewards, dtype=np.float64)
    nxt = np.zeros(rewards.shape[1])
    for t in reversed(range(len(rewards))):
        nxt = rewards[t] + gamma * (1.0 - dones[t]) * nxt
        out[t] = nxt
    return out


def _batches(step_of_row: np.ndarray, size: int, rng: np.random.Generator):
    """Row indices in batches of about ``size`` rows made of whole vector steps, in a
    random order of steps: the slots of one step share their global graph, so the policy
    encodes it once per batch (``policies.dedup``) instead of once per row."""
    steps, starts = np.unique(step_of_row, return_index=True)
    ends = np.append(starts[1:], len(step_of_row))
    batch: list[np.ndarray] = []
    rows = 0
    for k in rng.permutation(len(steps)):
        batch.append(np.arange(starts[k], ends[k]))
        rows += ends[k] - starts[k]
        if rows >= size:
            yield np.concatenate(batch)
            batch, rows = [], 0
    if batch:
        yield np.concatenate(batch)


def fit(
    model, data, settings: PretrainSettings, seed: int = 0, progress: bool = True
) -> dict[str, float]:
    """Clone the rule's commands into the controller and fit the critic to the returns."""
    policy = model.policy
    obs, cmd, rew, done = data
    active = obs[..., policy.layout.active.start] > 0.5
    returns = discounted_returns(rew, done.astype(np.float64), model.gamma)
    # the last steps' returns are cut by the end of the data: not fitted
    horizon = len(obs) // 4 if model.gamma >= 1 else min(len(obs) // 4, int(5 / (1 - model.gamma)))
    keep = active.copy()
    keep[len(obs) - horizon :] = False
    if not keep.any():
        raise ConfigError(
            f"pretrain: no CV acted in {len(obs)} rule steps; collect more (pretrain steps)"
        )
    x = torch.as_tensor(obs[active])
    scale = policy.control_scale.numpy() * TARGET_MARGIN
    y = torch.as_tensor(np.clip(cmd[active], -scale, scale))
    x_v = torch.as_tensor(obs[keep])
    g = torch.as_tensor(returns[keep], dtype=torch.float32)[:, None]
    rng = np.random.default_rng(seed)
    step_x = np.nonzero(active)[0]  # rows are step-major: obs[active] keeps step order
    step_v = np.nonzero(keep)[0]
    prefixes = _CONTROLLER if policy.hierarchical else _FLAT_ACTOR
    unit = policy.control_scale  # each command's half range
    actor = [p for n, p in policy.named_parameters() if n.startswith(prefixes)]
    critic = list(policy.critic.parameters())
    opt_a = torch.optim.Adam(actor, lr=settings.learning_rate)
    opt_c = torch.optim.Adam(critic, lr=settings.learning_rate)
    policy.value_norm.update(g)
    policy.set_training_mode(True)
    stats: dict[str, float] = {}
    for _ in progress_bar(range(settings.epochs), desc="warm start epochs", enabled=progress):
        for idx in _batches(step_x, settings.batch_size, rng):
            loss = ((_control_mean(policy, x[idx]) - y[idx]) / unit).square().sum(-1).mean()
            opt_a.zero_grad()
            loss.backward()
            opt_a.step()
            stats["pretrain/actor_mse"] = float(loss.detach())
        for idx in _batches(step_v, settings.batch_size, rng):
            v = policy.predict_values(x_v[idx])
            norm = policy.value_norm
            loss = (norm.normalize(v) - norm.normalize(g[idx])).square().mean()
            opt_c.zero_grad()
            loss.backward()
            opt_c.step()
            stats["pretrain/critic_mse"] = float(loss.detach())
    policy.set_training_mode(False)
    with torch.no_grad():
        policy.log_std.copy_(torch.log(settings.std * unit))
        err = _control_mean(policy, x[: settings.batch_size]) - y[: settings.batch_size]
        err = err.abs().mean(0)
    stats.update({f"pretrain/mean_abs_error_{i}": float(e) for i, e in enumerate(err)})
    stats["pretrain/rows"] = float(len(x))
    return stats


def _control_mean(policy, obs: torch.Tensor) -> torch.Tensor:
    """The controller's mean command under the policy's deterministic plan."""
    dist, controller = policy._actor(obs)
    if controller is None:
        return dist.gaussian.mean
    return controller(dist.plan(deterministic=True))


# what is cloned: the controller (the planner's encoder and heads are left as they are),
# or the whole actor of a flat policy
_CONTROLLER = ("controller.",)
_FLAT_ACTOR = ("planner.encoder.", "controller.")


def pretrain(model, settings: PretrainSettings, scenario: ScenarioConfig, progress: bool = True):
    """Collect rule rollouts in ``model.env`` and warm-start the actor and the critic;
    returns the fit statistics (also recorded in the model's logger)."""
    if not hasattr(model.policy, "control_dim"):
        raise ConfigError("pretrain: needs a CorridorPolicy (hier-gat, flat-gat, gcn, mlp...)")
    data = collect(model, settings, scenario, progress)
    stats = fit(model, data, settings, seed=int(model.seed or 0), progress=progress)
    return stats
