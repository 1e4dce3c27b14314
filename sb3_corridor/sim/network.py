"""Build the straight corridor network with ``netconvert`` and cache it by geometry.

Three edges in a line along the x axis, so a vehicle's x coordinate is its longitudinal
position relative to the segment start:

``up`` [-upstream_length, 0] -> ``seg`` [0, road_length]
-> ``down`` [road_length, road_length + downstream_length]
-> ``neck`` [.., + bottleneck_length] (only when ``bottleneck_length > 0``)

The ``neck`` edge is a bottleneck: its speed limit is ``bottleneck_speed``, so the
traffic queued behind it (on ``down`` and the segment) moves at the congested speed for
as long as the episode lasts, whatever the drivers desire (``traffic="jam"``).

Junctions between equal-width edges are straight, so netconvert keeps every edge at its
nominal length (internal lanes are 0.1 m long and have zero geometric length).

With ``junction`` on, the node after the segment is a signalised junction (netconvert's
own static traffic-light program) with a cross street of one lane each way, ``north``
(a left turn) and ``south`` (a right turn), and their incoming edges. netconvert cuts the
edges back by the junction's size; the node is placed so that the segment's lanes still
end at ``road_length``: that is the stop line.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

from sb3_corridor.sim.backend import SumoError, sumo_binary
from sb3_corridor.sim.config import ScenarioConfig

UPSTREAM_EDGE = "up"
SEGMENT_EDGE = "seg"
DOWNSTREAM_EDGE = "down"
BOTTLENECK_EDGE = "neck"
NORTH_EDGE, SOUTH_EDGE = "north", "south"  # the cross street, left and right of the EMV
JUNCTION_NODE = "exit"  # the traffic light's id is its node's
CROSS_LENGTH = 100.0  # [m] each arm of the cross street


def network_cache_dir() -> Path:
    """Folder for generated networks (``$SB3_CORRIDOR_CACHE`` or ``~/.cache/sb3_corridor``)."""
    root = os.environ.get("SB3_CORRIDOR_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "sb3_corridor"
    )
    path = Path(root) / "networks"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _geometry_key(cfg: ScenarioConfig) -> tuple:
    return (
        cfg.road_length,
        cfg.lanes,
        cfg.lane_width,
        cfg.speed_limit,
        cfg.upstream_length,
        cfg.downstream_length,
        cfg.bottleneck_length,
        cfg.bottleneck_speed,
        cfg.junction,
    )


def route_edges(cfg: ScenarioConfig) -> list[str]:
    """The edges every vehicle drives along, from the segment on."""
    edges = [SEGMENT_EDGE, DOWNSTREAM_EDGE]
    return [*edges, BOTTLENECK_EDGE] if cfg.bottleneck_length > 0 else edges


def emv_route_edges(cfg: ScenarioConfig, turn: int) -> list[str]:
    """The EMV's edges, from the upstream edge on: straight on (``turn`` 0) or, at a
    junction, into the cross street to its left (+1) or right (-1)."""
    if turn == 0:
        return [UPSTREAM_EDGE, *route_edges(cfg)]
    return [UPSTREAM_EDGE, SEGMENT_EDGE, NORTH_EDGE if turn > 0 else SOUTH_EDGE]


def build_network(cfg: ScenarioConfig, cache_dir: Path | None = None) -> Path:
    """Return the ``.net.xml`` for ``cfg``'s geometry, running netconvert on a cache miss.

    The file is written atomically (temp file + rename) so concurrent workers that miss
    the cache at the same time never read a half-written network.
    """
    cache_dir = cache_dir or network_cache_dir()
    digest = hashlib.sha1(repr(_geometry_key(cfg)).encode()).hexdigest()[:12]
    net_path = cache_dir / f"corridor_{digest}.net.xml"
    if net_path.exists():
        return net_path
    with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
        out = _netconvert(cfg, Path(tmp), cfg.road_length)
        if cfg.junction:  # move the node by the length netconvert cut off the segment
            cut = cfg.road_length - _segment_end(out)
            out = _netconvert(cfg, Path(tmp), cfg.road_length + cut)
            if abs(_segment_end(out) - cfg.road_length) > 0.01:
                raise SumoError("netconvert did not end the segment at road_length")
        os.replace(out, net_path)
    return net_path


def _segment_end(net: Path) -> float:
    """The x coordinate at which the segment's lanes end (its stop line at a junction)."""
    import sumolib  # only needed for the junction's geometry

    lane = sumolib.net.readNet(str(net)).getEdge(SEGMENT_EDGE).getLanes()[0]
    return float(lane.getShape()[-1][0])


def _netconvert(cfg: ScenarioConfig, tmp: Path, x_exit: float) -> Path:
    """Write the plain-XML network with the segment's end node at ``x_exit`` and run
    netconvert on it; returns the ``.net.xml`` in ``tmp``."""
    x3 = x_exit + cfg.downstream_length
    points = [("start", -cfg.upstream_length, 0.0), ("entry", 0.0, 0.0),
              (JUNCTION_NODE, x_exit, 0.0), ("end", x3, 0.0)]  # fmt: skip
    specs = [
        (UPSTREAM_EDGE, "start", "entry", cfg.speed_limit, cfg.lanes),
        (SEGMENT_EDGE, "entry", JUNCTION_NODE, cfg.speed_limit, cfg.lanes),
        (DOWNSTREAM_EDGE, JUNCTION_NODE, "end", cfg.speed_limit, cfg.lanes),
    ]
    if cfg.bottleneck_length > 0:
        points.append(("neck_end", x3 + cfg.bottleneck_length, 0.0))
        specs.append((BOTTLENECK_EDGE, "end", "neck_end", cfg.bottleneck_speed, cfg.lanes))
    if cfg.junction:
        points += [("n", x_exit, CROSS_LENGTH), ("s", x_exit, -CROSS_LENGTH)]
        specs += [(NORTH_EDGE, JUNCTION_NODE, "n", cfg.speed_limit, 1),
                  (f"{NORTH_EDGE}_in", "n", JUNCTION_NODE, cfg.speed_limit, 1),
                  (SOUTH_EDGE, JUNCTION_NODE, "s", cfg.speed_limit, 1),
                  (f"{SOUTH_EDGE}_in", "s", JUNCTION_NODE, cfg.speed_limit, 1)]  # fmt: skip

    def node_type(nid: str) -> str:
        return "traffic_light" if cfg.junction and nid == JUNCTION_NODE else "priority"

    nodes = "\n".join(
        f'  <node id="{nid}" x="{x:.3f}" y="{y:.3f}" type="{node_type(nid)}"/>'
        for nid, x, y in points
    )
    edges = "\n".join(
        f'  <edge id="{eid}" from="{a}" to="{b}" numLanes="{n}" width="{cfg.lane_width}" '
        f'speed="{v}"/>'
        for eid, a, b, v, n in specs
    )
    nod = tmp / "corridor.nod.xml"
    edg = tmp / "corridor.edg.xml"
    out = tmp / "corridor.net.xml"
    nod.write_text(f"<nodes>\n{nodes}\n</nodes>\n")
    edg.write_text(f"<edges>\n{edges}\n</edges>\n")
    cmd = [
        sumo_binary("netconvert"),
        "--node-files",
        str(nod),
        "--edge-files",
        str(edg),
        "--output-file",
        str(out),
        "--no-turnarounds",
        "true",
        "--offset.disable-normalization",
        "true",
        "--no-warnings",
        "true",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if result.returncode != 0 or not out.exists():
        raise SumoError(f"netconvert failed ({result.returncode}): {result.stderr.strip()}")
    return out
