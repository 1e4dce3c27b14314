"""Do SUMO's human drivers still leave the closed lane of ``congested-incident`` without
speed-gain moves (``hv_speed_gain: 0``)?

Plays 8 ``nocontrol`` episodes (middle lane closed, 33 % CV, seed 1) with SUMO's default
lane-change parameters and with ``hv_speed_gain: 0``, and prints per episode the human
drivers in the closed lane after the first step (those ahead of the incident included),
how many of them were later seen in another lane, and T_EMV. Used by
``reports/findings.md`` ("The collisions beside the closed lane"). Run from the
repository root: ``python reports/scripts/incident_merges.py`` (about a minute).
"""

from __future__ import annotations

from sb3_corridor.envs.config import EnvConfig
from sb3_corridor.envs.corridor_env import CorridorParallelEnv
from sb3_corridor.evaluation.runner import _PolicyRunner
from sb3_corridor.evaluation.stats import episode_seeds

CLOSED = 1


def main() -> None:
    for gain in (None, 0.0):
        runner = _PolicyRunner("nocontrol")
        cfg = runner.env_config(
            EnvConfig.from_kwargs(
                scenario="congested-incident",
                incident_lane=CLOSED,
                cv_rate=0.33,
                hv_speed_gain=gain,
            )
        )
        env = CorridorParallelEnv(cfg)
        rows = []
        for seed in episode_seeds(1, 8):
            env.reset(seed=seed)
            veh = env.simulation.api.vehicle
            env.step({})
            humans = [i for i in veh.getIDList() if veh.getTypeID(i).startswith("hv")]
            in_closed = {i for i in humans if veh.getLaneIndex(i) == CLOSED}
            left: set[str] = set()
            while env.agents:
                env.step({})
                present = set(veh.getIDList())
                moved = {i for i in in_closed - left if i in present}
                left |= {i for i in moved if veh.getLaneIndex(i) != CLOSED}
            rows.append((len(in_closed), len(left), round(env.last_episode_metrics["t_emv"], 1)))
        env.close()
        share = sum(r[1] for r in rows) / max(1, sum(r[0] for r in rows))
        print(f"hv_speed_gain {gain}: (in the closed lane, left it, T_EMV) per episode {rows}; "
              f"share that left {share:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
