"""``congested-mix``: one episode of each variant in turn, one observation layout for all.

Config (no SUMO): the variants' scenarios, the union of their fields, bad mixtures in one
line, a mixture model on each variant (``SavedModel``). Real SUMO (``slow``): a seed gives
the same variant and episode again, and each episode fills only its own variant's field.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.observation import ObservationEncoder
from sb3_corridor.sim.config import ConfigError
from tests.conftest import rollout


def mix(**kw) -> EnvConfig:
    return EnvConfig.from_kwargs(scenario="congested-mix", **kw)


def test_the_mixture_runs_each_variant_on_one_layout():
    cfg = mix()
    assert cfg.mixture == ("incident", "2emv", "junction")
    want = ("incident", "follower", "junction")
    assert cfg.scenario.observe_variants == want
    layouts = {ObservationEncoder(s, cfg.max_vehicles).layout for s in cfg.variants.values()}
    assert layouts == {ObservationEncoder(cfg.scenario, cfg.max_vehicles).layout}
    inc, two, jn = (cfg.variants[k] for k in cfg.mixture)
    assert inc.incident_vehicles == 2 and not inc.junction and inc.emv_count == 1
    assert two.emv_count == 2 and two.incident_vehicles == 0 and not two.junction
    assert jn.junction and jn.incident_vehicles == 0 and jn.emv_count == 1
    # slots and rows hold the largest variant (the second EMV's upstream queue)
    assert cfg.agent_slots == max(s.max_cvs for s in cfg.variants.values())
    assert cfg.variant_config("junction").mixture == ()
    assert EnvConfig.from_kwargs(**cfg.to_dict()) == cfg
    # a plain scenario's dict has no mixture key, and no variant fields
    assert "mixture" not in EnvConfig.from_kwargs(scenario="congested").to_dict()


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"mixture": ["fog"]}, "mixture must be a list of plain, incident, 2emv, junction"),
        ({"mixture": "incident"}, "mixture must be a list of"),
        ({"mixture": ["plain", "incident"], "lanes": 2}, "variant 'incident' has 3 lanes"),
        ({"mixture": ["2emv"], "max_vehicles": 72}, "max_vehicles must be an int >= 92"),
        ({"observe_variants": ["weather"]}, "observe_variants must be a list of"),
    ],
)
def test_a_bad_mixture_is_one_line_naming_the_field(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        EnvConfig.from_kwargs(scenario="congested-mix", **kwargs)


def test_a_mixture_model_runs_on_each_variant_and_a_variant_model_only_on_its_own():
    from sb3_corridor.saved import SavedModel

    plain = SavedModel.read("pretrained:congested-hier-gat")
    fields = ("incident", "follower", "junction")
    mixed = replace(plain, variant=fields, trained_env={"scenario": "congested-mix"},
                    max_vehicles=96)  # fmt: skip
    assert mixed.trained_on_mixture
    on_incident = mixed.env_config(EnvConfig.from_kwargs(scenario="congested-incident"))
    assert on_incident.scenario.observe_variants == fields
    assert ObservationEncoder(on_incident.scenario, 96).layout.variant_size == 14
    assert mixed.observation_size(on_incident) is None  # the whole observation
    junction_only = replace(plain, variant=("junction",),
                            trained_env={"scenario": "congested-junction"})  # fmt: skip
    assert not junction_only.trained_on_mixture
    with pytest.raises(ValueError, match="trained with the junction observation field"):
        junction_only.env_config(EnvConfig.from_kwargs(scenario="congested-incident"))


# ------------------------------------------------------------------ real SUMO
@pytest.mark.slow
def test_a_seed_gives_the_same_variant_and_episode_and_only_its_field_is_filled(make_env):
    from sb3_corridor.baselines import get_baseline

    rule = get_baseline("informed")
    env = make_env(rule.env_config(mix(cv_rate=1.0, time_limit=60.0)))
    lay = env.layout
    fields = {"incident": lay.incident_info, "2emv": lay.follower_info,
              "junction": lay.junction_info}  # fmt: skip
    filled: dict[str, set[str]] = {}

    def policy(env, obs):
        batch = np.stack([obs[a] for a in env.agents])
        on = batch[:, 0] > 0.5
        seen = filled.setdefault(env.variant, set())
        seen |= {k for k, where in fields.items() if np.abs(batch[on][:, where]).sum() > 0}
        acts = rule.act(batch, env.layout, env.config.scenario)
        return dict(zip(env.agents, acts, strict=True))

    runs = {}
    for seed in range(6):
        runs[seed] = (rollout(env, seed, policy), env.variant)
    assert len({v for _, v in runs.values()}) >= 2  # the seeds draw different variants
    for variant, seen in filled.items():
        assert seen == {variant}, variant  # the other variants' fields stay zero
    for seed in (0, 1):
        assert (rollout(env, seed, policy), env.variant) == runs[seed]
    # the last step's infos name the variant (training's monitor.csv column)
    obs, _ = env.reset(seed=2)
    while env.agents:
        obs, _, _, _, infos = env.step(policy(env, obs))
    assert {i["variant"] for i in infos.values()} == {runs[2][1]}
