"""Who hit whom: a record of each collision SUMO reports, to tell a policy's crash from the
simulator's.

SUMO runs with ``collision.action=warn`` (``sim.simulation``): the vehicles stay where
they are, so a collision is reported again on every step they overlap. The simulation
keeps the first report of each (collider, victim) pair per episode, with what TraCI says
about both vehicles at that step: their kind (``emv``, ``cv``, ``hv``, ``blocker``), lane,
lateral offset from the lane's centre, speed and the lane-change reason SUMO's model had,
and what the simulation adds: how far each moved sideways in the last
:data:`LATERAL_WINDOW` seconds, the lateral gap between their bodies, and a CV's last
lateral or lane command. :func:`cause` reads the record as the CVs' doing or not. That is
what showed the collisions on ``congested-incident`` to be human drivers passing a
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
# [s] how far back a record looks for a lateral move or command of either side
LATERAL_WINDOW = 1.5
# [m] a lateral move towards the other vehicle shorter than this is not a cut-in
CUT_IN = 0.2
CAUSES = ("cv", "other")


def vehicle_kind(type_id: str) -> str:
    """``emv`` / ``cv`` / ``hv`` / ``blocker`` of a SUMO type id; SUMO gives a vehicle its
    own copy of its type once one of its attributes is set (``hv@v18``)."""
    base = type_id.split("@", 1)[0]
    return base if base in KINDS else "other"


def lane_change_reasons(state: int) -> list[str]:
    """The names of the reason bits set in a SUMO lane-change state."""
    return [name for name, bit in LANE_CHANGE_REASONS.items() if state & bit]


def collision_record(
    api: Any, collision: Any, time: float, context: dict[str, Any] | None = None
) -> dict[str, Any]:
    """One JSON-ready record of a SUMO collision (``simulation.getCollisions()`` item) at
    episode time ``time``, with both vehicles' state read through ``api`` and the
    simulation's ``context``: per role ``moved_lat`` and a CV's ``command``, and the
    bodies' ``lateral_gap``."""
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
            **(context or {}).get(role, {}),
        }
    if context and "lateral_gap" in context:
        record["lateral_gap"] = context["lateral_gap"]
    record["cause"] = cause(record)
    return record


def _cut_in(side: dict[str, Any], other: dict[str, Any]) -> bool:
    """Whether ``side`` moved sideways towards ``other`` in the record's window (its
    lateral offset grew towards the other's: ``moved_lat`` signed like the lanes)."""
    towards = 1.0 if (other["lane"], other["lateral"]) > (side["lane"], side["lateral"]) else -1.0
    return towards * side.get("moved_lat", 0.0) > CUT_IN


def cause(record: dict[str, Any]) -> str:
    """``"cv"`` when a CV's action made the collision, else ``"other"``.

    The one that moved sideways into the other's path made it (a cut-in); without a
    cut-in, or when both moved, the collider (the one that drove into the other) did. A
    CV's doing is a CV cutting in or a CV driving into a vehicle that did not cut in
    (its speed command, which the safety layer caps). A human driver's cut-in in front of
    a CV, or any collision without a CV, is "other": under ``nocontrol`` that is the
    simulator's own rate."""
    a, b = record["collider"], record["victim"]
    a_in, b_in = _cut_in(a, b), _cut_in(b, a)
    doer = b if (b_in and not a_in) else a
    return "cv" if doer["kind"] == "cv" else "other"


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


def collision_rates(episodes: list[dict[str, Any]]) -> dict[str, float]:
    """The share of ``episodes`` with at least one collision of each :data:`CAUSES` (a
    record stored before causes were kept is read with :func:`cause`)."""
    n = max(len(episodes), 1)
    causes = [{r.get("cause") or cause(r) for r in ep.get("collisions", ())} for ep in episodes]
    return {c: sum(c in found for found in causes) / n for c in CAUSES}


def format_collision_rate(summary: dict[str, Any], digits: int = 1) -> str:
    """A policy summary's collision rate for a table: all episodes with a collision, and in
    brackets those with one a CV's action caused (``"2.0 % (CV 0.0 %)"``)."""
    text = f"{100 * summary['collision_rate']:.{digits}f} %"
    cv = (summary.get("collision_cause") or {}).get("cv")
    return text if cv is None else f"{text} (CV {100 * cv:.{digits}f} %)"


def base_rate_note(summaries: list[dict[str, Any]]) -> str:
    """The line printed under a table with a ``nocontrol`` row: its collisions, which no
    CV caused, are the simulator's base rate (``""`` without that row)."""
    rows = [r for r in summaries if r.get("policy") == "nocontrol" and "collision_rate" in r]
    if not rows:
        return ""
    return (
        f"collisions: episodes with one (with one a CV's action caused, sim.collisions.cause); "
        f"nocontrol's {100 * rows[0]['collision_rate']:.1f} % is the simulator's base rate"
    )
