"""The scenario variant's observation fields (incident, second EMV, junction) reach the
policy: the strategy / control heads and the value head read them (the graph's node
features do not carry them), and a plain scenario's policy has no such input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_corridor.envs import CorridorParallelEnv
from sb3_corridor.policies import HierGATPolicy


def _junction_batch():
    env = CorridorParallelEnv(scenario="congested-junction", action_mode="maneuver", cv_rate=1.0)
    try:
        obs, _ = env.reset(seed=2)
        for _ in range(4):  # V2X messages arrive: the turn is known
            obs, *_ = env.step({})
        batch = np.stack([obs[a] for a in env.possible_agents])
        return batch, env.observation_space("cv_0"), env.action_space("cv_0"), env.layout
    finally:
        env.close()


@pytest.mark.slow
def test_the_junction_turn_changes_the_policys_actions_and_values():
    batch, space_obs, space_act, layout = _junction_batch()
    torch.manual_seed(0)
    policy = HierGATPolicy(space_obs, space_act, lambda _: 3e-4)
    active = batch[:, layout.active][:, 0] > 0.5
    assert active.any() and layout.variant_size == 8
    right, left = batch.copy(), batch.copy()
    turn = slice(layout.junction_info.start, layout.junction_info.start + 3)
    right[active, turn] = [1.0, 0.0, 0.0]
    left[active, turn] = [0.0, 0.0, 1.0]
    with torch.no_grad():
        acts = [policy.predict(obs, deterministic=True)[0][active] for obs in (right, left)]
        values = [policy.predict_values(torch.as_tensor(obs))[active] for obs in (right, left)]
    assert not np.array_equal(acts[0], acts[1])  # the heads read the turn
    assert not torch.allclose(values[0], values[1])  # so does the value head


def test_a_plain_scenarios_layout_has_no_variant_fields():
    from sb3_corridor.envs.observation import ObservationLayout

    assert ObservationLayout(20, v2x=True).variant_size == 0
    assert ObservationLayout(20, v2x=True, incident=True, junction=True).variant_size == 10


def test_a_plain_scenarios_model_runs_on_a_variant_without_its_fields():
    from dataclasses import replace

    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.envs.observation import ObservationEncoder
    from sb3_corridor.saved import SavedModel

    saved = SavedModel.read("pretrained:congested-hier-gat")
    assert saved.variant == ()
    junction = saved.env_config(EnvConfig.from_kwargs(scenario="congested-junction"))
    full = ObservationEncoder(junction.scenario, saved.max_vehicles).layout
    assert saved.observation_size(junction) == full.size - 8  # the junction field cut off
    plain = saved.env_config(EnvConfig.from_kwargs(scenario="congested"))
    assert saved.observation_size(plain) is None
    trained_at_junction = replace(saved, variant=("junction",))
    assert trained_at_junction.observation_size(junction) is None
    with pytest.raises(ValueError, match="trained with the junction observation field"):
        trained_at_junction.env_config(EnvConfig.from_kwargs(scenario="congested"))


@pytest.mark.slow
def test_the_shipped_model_is_evaluated_on_the_junction():
    from sb3_corridor.envs.config import EnvConfig
    from sb3_corridor.evaluation.runner import evaluate_policies

    cfg = EnvConfig.from_kwargs(scenario="congested-junction", cv_rate=1.0)
    (row,) = evaluate_policies(["pretrained:congested-hier-gat"], cfg, [1], n_jobs=1,
                               progress=False)  # fmt: skip
    assert row["t_emv"]["mean"] > 16.0
