"""The observation layout a policy reads: given explicitly, since the size alone misreads
the layout with all four optional fields (``congested-mix``: v2x 1 + incident 2 +
follower 4 + junction 8 = 15 entries, more than one vehicle row's 14).

No SUMO: configs, the scripted corridor env, a saved model read back.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_corridor.algos import MAPPO
from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.observation import ObservationLayout
from sb3_corridor.envs.scenarios import SCENARIOS
from tests.algos.scripted import ScriptedVecEnv

T, SLOTS = 4, 2
ALL = {"v2x": True, "incident": True, "follower": True, "junction": True}


def _mixture_env() -> ScriptedVecEnv:
    active = np.ones((T + 1, SLOTS), bool)
    return ScriptedVecEnv(active, np.zeros((T, SLOTS)), np.zeros(T, bool), **ALL)


def test_the_mixtures_size_reads_as_one_more_vehicle_row_and_only_v2x():
    layout = EnvConfig.from_kwargs(scenario="congested-mix").layout
    assert layout.v2x and layout.incident and layout.follower and layout.junction
    misread = ObservationLayout.from_size(layout.size)
    assert misread == ObservationLayout(layout.max_vehicles + 1, v2x=True)
    assert layout.size_is_ambiguous
    # without v2x the three variant fields are 14 entries: one vehicle row exactly
    plain = EnvConfig.from_kwargs(scenario="congested-mix", v2x=False).layout
    assert ObservationLayout.from_size(plain.size) == ObservationLayout(plain.max_vehicles + 1)
    assert ObservationLayout.read(plain.size, plain.to_dict()) == plain
    # every other preset's size names its layout
    for name in SCENARIOS:
        other = EnvConfig.from_kwargs(scenario=name).layout
        assert other.size_is_ambiguous == (name == "congested-mix"), name
        assert ObservationLayout.from_dict(other.to_dict(), other.size) == other


def test_training_gives_the_policy_the_envs_layout(tmp_path):
    from sb3_corridor.training.settings import build_settings

    for scenario in ("congested", "congested-mix"):
        settings = build_settings("mappo", "quick", scenario)
        given = settings.algo_kwargs["policy_kwargs"]["observation_layout"]
        assert ObservationLayout.from_dict(given) == settings.env.layout


def test_a_policy_given_the_layout_reads_the_variant_fields_and_keeps_them(tmp_path):
    from sb3_corridor.saved import SavedModel

    env = _mixture_env()
    lay = env.layout
    assert lay.size_is_ambiguous and lay.variant_size == 14
    guessed = MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, seed=0)
    assert guessed.policy.layout.max_vehicles == lay.max_vehicles + 1
    assert guessed.policy.layout.variant_size == 0
    kwargs = {"observation_layout": lay.to_dict(), "corridor_context": True}
    model = MAPPO("hier-gat", env, n_steps=T, batch_size=T * SLOTS, seed=0, policy_kwargs=kwargs)
    assert model.policy.layout == lay
    assert model.policy._get_constructor_parameters()["observation_layout"] == lay.to_dict()
    obs = torch.as_tensor(env.reset())
    turned = obs.clone()
    turned[:, lay.junction_info.start + 2] = 1.0  # the EMV turns left
    with torch.no_grad():
        torch.nn.init.normal_(model.policy.planner.corridor_head.weight)
        a, _ = model.policy._actor(obs)
        b, _ = model.policy._actor(turned)
    assert not torch.allclose(a.corridor.logits, b.corridor.logits)
    path = tmp_path / "mix.zip"
    model.save(path)
    assert MAPPO.load(path, env=env).policy.layout == lay
    saved = SavedModel.read(str(path))
    assert saved.max_vehicles == lay.max_vehicles and saved.v2x
    assert saved.variant == ("incident", "follower", "junction")


@pytest.mark.parametrize(
    "data, needle",
    [
        ({"v2x": True}, "observation_layout must be a mapping with max_vehicles"),
        ({"max_vehicles": 4, "fog": True}, "observation_layout must be a mapping"),
        ({"max_vehicles": 0}, "max_vehicles must be an integer >= 1"),
        ({"max_vehicles": 4, "v2x": "yes"}, "v2x must be true or false"),
        ({"max_vehicles": 5, **ALL}, "has 109 entries, the observation 95"),
    ],
)
def test_a_bad_layout_is_one_line(data, needle):
    env = _mixture_env()
    with pytest.raises(ValueError, match=needle):
        MAPPO("hier-gat", env, n_steps=T, policy_kwargs={"observation_layout": data})


def test_maac_and_qmix_refuse_the_ambiguous_observation(tmp_path):
    from sb3_corridor.sim.config import ConfigError
    from sb3_corridor.training.settings import build_settings

    for algo in ("maac", "qmix"):
        env = {"max_vehicles": 96}  # their presets' 72 rows do not hold the second EMV's queue
        with pytest.raises(ConfigError, match=f"scenario: {algo} cannot read this observation"):
            build_settings(algo, "quick", "congested-mix", env_kwargs=env)
