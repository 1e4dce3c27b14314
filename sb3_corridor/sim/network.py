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
    )


def route_edges(cfg: ScenarioConfig) -> list[str]:
    """The edges every vehicle drives along, from the segment on."""
    edges = [SEGMENT_EDGE, DOWNSTREAM_EDGE]
    return [*edges, BOTTLENECK_EDGE] if cfg.bottleneck_length > 0 else edges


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
    x3 = cfg.road_length + cfg.downstream_length
    points = [("start", -cfg.upstream_length), ("entry", 0.0), ("exit", cfg.road_length)]
    points.append(("end", x3))
    specs = [
        (UPSTREAM_EDGE, "start", "entry", cfg.speed_limit),
        (SEGMENT_EDGE, "entry", "exit", cfg.speed_limit),
        (DOWNSTREAM_EDGE, "exit", "end", cfg.speed_limit),
    ]
    if cfg.bottleneck_length > 0:
        points.append(("neck_end", x3 + cfg.bottleneck_length))
        specs.append((BOTTLENECK_EDGE, "end", "neck_end", cfg.bottleneck_speed))
    nodes = "\n".join(
        f'  <node id="{nid}" x="{x:.3f}" y="0" type="priority"/>' for nid, x in points
    )
    lane_attrs = f'numLanes="{cfg.lanes}" width="{cfg.lane_width}"'
    edges = "\n".join(
        f'  <edge id="{eid}" from="{a}" to="{b}" {lane_attrs} speed="{v}"/>'
        for eid, a, b, v in specs
    )
    with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
        nod = Path(tmp) / "corridor.nod.xml"
        edg = Path(tmp) / "corridor.edg.xml"
        out = Path(tmp) / "corridor.net.xml"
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
        os.replace(out, net_path)
    return net_path
