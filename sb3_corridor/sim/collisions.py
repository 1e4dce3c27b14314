"""Who hit whom: a record of each collision SUMO reports, to tell a policy's crash from the
simulator's.

SUMO runs with ``collision.action=warn`` (``sim.simulation``): the vehicles stay where
they are, so a collision is reported again on every step they overlap. The simulation
keeps the first report of each (collider, victim) pair per episode, with what TraCI says
about both vehicles at that step: their kind (``emv``, ``cv``, ``hv``, ``blocker``), lane,
lateral offset from the lane's centre, speed and the lane-change reason SUMO's model had.
That is what showed the collisions on ``congested-incident`` to be human drivers passing a
CV inside their shared lane (``reports/findings.md``, "The collisions beside the closed
lane"). Episode records carry the list as ``collisions`` (``evaluation.runner``).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

# SUMO's lane-change reason bits (TraCI constants LCA_*, the same in libsumo and traci;
# written out so that this module does not import traci for eight integers)
LANE_CHANGE_REASONS = {
    "left": 2,
    "right": 4,
    "strategic": 8,
    "cooperative": 16,
    "speed gain": 32,
    "keep right": 64,
    "traci": 128,
    "urgent": 256,
    "sublane": 32768,
}
KINDS = ("emv", "cv", "hv", "blocker")


def vehicle_kind(type_id: str) -> str:
    """``emv`` / ``cv`` / ``hv`` / ``blocker`` of a SUMO type id; SUMO gives a vehicle its
    own copy of its type once one of its attributes is set (``hv@v18``)."""
    base = type_id.split("@", 1)[0]
    return base if base in KINDS else "other"


def lane_change_reasons(state: int) -> list[str]:
    """The names of the reason bits set in a SUMO lane-change state."""
    return [name for name, bit in LANE_CHANGE_REASONS.items() if state & bit]


def collision_record(api: Any, collision: Any, time: float) -> dict[str, Any]:
    """One JSON-ready record of a SUMO collision (``simulation.getCollisions()`` item) at
    episode time ``time``, with both vehicles' state read through ``api``."""
    veh = api.vehicle
    record: dict[str, Any] = {"t": round(float(time), 2), "type": collision.type}
    for role, vid, type_id, speed in (
        ("collider", collision.collider, collision.colliderType, collision.colliderSpeed),
        ("victim", collision.victim, collision.victimType, collision.victimSpeed),
    ):
        record[role] = {
            "id": vid,
            "kind": vehicle_kind(type_id),
            "speed": round(float(speed), 2),
            "lane": int(veh.getLaneIndex(vid)),
            "lateral": round(float(veh.getLateralLanePosition(vid)), 3),
            "reasons": lane_change_reasons(int(veh.getLaneChangeState(vid, 1)[0])),
        }
    return record


def pattern(record: dict[str, Any]) -> str:
    """A short class of a collision: the two kinds and whether they share a lane, e.g.
    ``hv -> cv, same lane``."""
    a, b = record["collider"], record["victim"]
    where = "same lane" if a["lane"] == b["lane"] else "adjacent lanes"
    return f"{a['kind']} -> {b['kind']}, {where}"


def summarize_collisions(episodes: list[dict[str, Any]]) -> dict[str, int]:
    """Collisions (first contact of each pair) by :func:`pattern`, most frequent first,
    over episode records that carry ``collisions``."""
    counts = Counter(pattern(r) for ep in episodes for r in ep.get("collisions", ()))
    return dict(counts.most_common())
