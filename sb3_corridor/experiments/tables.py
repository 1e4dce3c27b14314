"""The experiment grids of the paper's Tables I-VIII: columns (scenarios) x rows (methods).

Every column is a set of scenario overrides on the default road (2 lanes, 200 m, EMV
12 m/s); every cell is evaluated on the same fixed seed list (``evaluation.stats``), so
rows are paired. Baseline rows (physical floor, no control, SUMO bluelight, the
``throttle`` sentinel, the rule heuristic) are in every evaluated table: they are what
"delay removed" is measured against and what the paper lacks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sb3_corridor.envs.scenarios import PAPER_LEVELS, paper_vehicles

# throttle: the anti-gaming sentinel (every CV at full acceleration in its lane)
BASELINE_ROWS = ("empty", "nocontrol", "bluelight", "throttle", "heuristic")
MAIN_ROWS = ("maac", "qmix", "gnn-flat", "gnn-mappo")
ABLATION_ROWS = (
    "gnn-mappo",
    "gnn-flat",
    "no-edge",
    "gcn",
    "mlp",
    "no-curriculum",
    "no-gae",
    "trpo",
    "no-smoothness",
    "no-efficiency",
    "high-safety",
)


@dataclass(frozen=True)
class Column:
    """One scenario of a table.

    :param key: identifier (``paper_claims.yml`` column key)
    :param label: column header
    :param env: scenario overrides (``EnvConfig.from_kwargs`` keys)
    """

    key: str
    label: str
    env: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TableSpec:
    """One table: what is evaluated and how it is shown.

    :param name: CLI name and report file stem
    :param title: heading
    :param paper: the paper's table it regenerates
    :param columns: scenarios (one for metric tables)
    :param rows: trained-method rows, in order (shown when runs exist)
    :param metrics: shown metrics; a single one is shown per column
    :param seed_offset: added to ``--seed`` (generalization: seeds used nowhere else)
    """

    name: str
    title: str
    paper: str
    columns: tuple[Column, ...]
    rows: tuple[str, ...]
    metrics: tuple[str, ...] = ("t_emv",)
    seed_offset: int = 0


MEDIUM = {"vehicles": paper_vehicles("medium")}
ALL = f"{PAPER_LEVELS['light'][0][0]}-{PAPER_LEVELS['heavy'][0][1]}"  # 6-18
TABLES: dict[str, TableSpec] = {
    t.name: t
    for t in (
        TableSpec(
            "main",
            "Performance comparison across all methods",
            "Table I",
            (Column("all", f"{ALL} vehicles, 0-100 % CV", {"vehicles": ALL, "cv_rate": "0-1"}),),
            MAIN_ROWS,
            metrics=(
                "t_emv",
                "t_corridor",
                "collision_rate",
                "traffic_efficiency",
                "delay_removed",
                "sample_episodes",
            ),
        ),
        TableSpec(
            "penetration",
            f"EMV travel time vs CV penetration ({MEDIUM['vehicles']} vehicles)",
            "Table II",
            tuple(
                Column(f"cv{round(100 * r)}", f"{round(100 * r)} % CV", {**MEDIUM, "cv_rate": r})
                for r in (0.0, 0.33, 0.67, 1.0)
            ),
            (*MAIN_ROWS, "trpo"),  # every algorithm of the training issue (TRPO: not in the paper)
        ),
        TableSpec(
            "scalability",
            "EMV travel time vs traffic density (67 % CV)",
            "Table III",
            tuple(
                Column(
                    level,
                    f"{paper_vehicles(level)} vehicles",
                    {"vehicles": paper_vehicles(level), "cv_rate": 0.67},
                )
                for level in PAPER_LEVELS
            ),
            MAIN_ROWS,
        ),
        TableSpec(
            "ablation",
            f"Ablations (medium: {MEDIUM['vehicles']} vehicles, 33-67 % CV)",
            "Table IV",
            (
                Column(
                    "medium",
                    f"{MEDIUM['vehicles']} vehicles, 33-67 % CV",
                    {**MEDIUM, "cv_rate": "0.33-0.67"},
                ),
            ),
            ABLATION_ROWS,
            metrics=("t_emv", "t_corridor", "collision_rate", "delay_removed"),
        ),
        TableSpec(
            "generalization",
            "Generalization: denser traffic, longer road, faster EMV (67 % CV)",
            "Tables V-VII",
            (
                Column("train", f"{MEDIUM['vehicles']} veh (train)", {**MEDIUM, "cv_rate": 0.67}),
                Column("density", "20-25 vehicles", {"vehicles": "20-25", "cv_rate": 0.67}),
                Column("length", "300 m road", {**MEDIUM, "cv_rate": 0.67, "road_length": 300.0}),
                Column("speed", "EMV 15 m/s", {**MEDIUM, "cv_rate": 0.67, "emv_speed": 15.0}),
            ),
            MAIN_ROWS,
            seed_offset=7919,
        ),
    )
}
COMPUTE = "compute"  # Table VIII: measured from models and run folders, no grid
EXPERIMENTS = (*TABLES, COMPUTE)
