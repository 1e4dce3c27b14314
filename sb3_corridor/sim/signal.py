"""The traffic light at the segment's end (``junction``): its state, and pre-emption.

The program is netconvert's own static one for the junction (``sim.network``): the
approach (the segment) green, its yellow, then the cross street's green and yellow. This
module only reads it and moves it through SUMO's traffic-light API:

* at the episode start the approach is red for ``EpisodeSpec.red_remaining`` more
  seconds (the cross street's green, then its yellow), so a queue stands at the stop line;
* every step it reports the state of the EMV's own movement (its lane-to-edge link):
  red / yellow / green and the seconds to the next switch (the CVs' V2I information);
* with ``preempt_distance`` > 0 (the ``preempt`` baseline) it gives the approach green
  once the EMV is that close to the stop line: the cross street's green ends at once
  (its yellow is kept), a yellow on the approach goes back to green, and the approach's
  green is held until the EMV has crossed the stop line; then the program runs on.

The EMV itself may cross a red light at ``emv_red_speed`` (SUMO's junction-model
parameters ``jmDriveAfterRedTime`` / ``jmDriveRedSpeed`` on its type), like SUMO's
bluelight device, which also ignores red lights.
"""

from __future__ import annotations

from sb3_corridor.sim.config import ScenarioConfig
from sb3_corridor.sim.network import (
    JUNCTION_NODE,
    NORTH_EDGE,
    SEGMENT_EDGE,
    SOUTH_EDGE,
    route_edges,
)

RED, YELLOW, GREEN = 0, 1, 2  # ``Snapshot.signal`` codes (-1: no junction)
HOLD = 1.0  # [s] a held green is extended this far ahead whenever it is about to end


def _code(char: str) -> int:
    return GREEN if char in "Gg" else YELLOW if char in "yY" else RED


def turn_target(cfg: ScenarioConfig, turn: int) -> str:
    """The edge the EMV enters after the stop line: on, or the cross street's left or
    right arm."""
    return {0: route_edges(cfg)[1], 1: NORTH_EDGE, -1: SOUTH_EDGE}[turn]


def _edge(lane_id: str) -> str:
    return lane_id.rsplit("_", 1)[0]


def turn_lanes(api, cfg: ScenarioConfig, turn: int) -> list[int]:
    """The segment's lanes from which SUMO's connections lead where the EMV turns."""
    target = turn_target(cfg, turn)
    return [
        i
        for i in range(cfg.lanes)
        if any(_edge(link[0]) == target for link in api.lane.getLinks(f"{SEGMENT_EDGE}_{i}"))
    ]


class ApproachSignal:
    """The junction's traffic light as the EMV's approach sees it.

    :param api: the running SUMO's TraCI API
    :param config: the scenario (``preempt_distance``, ``road_length``)
    :param emv_lane: a segment lane from which the EMV can make its turn
    :param turn: the EMV's turn (-1 right, 0 straight, +1 left)
    """

    def __init__(self, api, config: ScenarioConfig, emv_lane: int, turn: int) -> None:
        self.api = api
        self.config = config
        self.tls = JUNCTION_NODE
        target = turn_target(config, turn)
        links = api.trafficlight.getControlledLinks(self.tls)
        approach = [i for i, ls in enumerate(links) if ls and ls[0][0].startswith(SEGMENT_EDGE)]
        self.link = next(
            i for i in approach
            if links[i][0][0] == f"{SEGMENT_EDGE}_{emv_lane}"
            and _edge(links[i][0][1]) == target
        )  # fmt: skip
        logic = api.trafficlight.getAllProgramLogics(self.tls)[0]
        states = [p.state for p in logic.phases]
        self.durations = [p.duration for p in logic.phases]

        def phase(approach_code: int, cross_code: int | None) -> int:
            for k, s in enumerate(states):
                cross = [_code(c) for i, c in enumerate(s) if i not in approach]
                if all(_code(s[i]) == approach_code for i in approach) and (
                    cross_code is None or cross_code in cross
                ):
                    return k
            raise ValueError(f"no such phase in {states}")

        self.approach_green = phase(GREEN, None)
        self.approach_yellow = phase(YELLOW, None)
        self.cross_green = phase(RED, GREEN)
        self.cross_yellow = phase(RED, YELLOW)
        self.preempted = False  # the approach's green is being held for the EMV

    def start(self, red: float) -> None:
        """Put the approach at red for ``red`` more seconds (cross green, then yellow)."""
        tl = self.api.trafficlight
        yellow = self.durations[self.cross_yellow]
        if red > yellow:
            tl.setPhase(self.tls, self.cross_green)
            tl.setPhaseDuration(self.tls, red - yellow)
        else:
            tl.setPhase(self.tls, self.cross_yellow)
            tl.setPhaseDuration(self.tls, max(red, 0.01))
        self.preempted = False

    def read(self) -> tuple[int, float]:
        """The EMV's movement now (``RED`` / ``YELLOW`` / ``GREEN``) and the seconds to the
        signal's next switch."""
        state = self.api.trafficlight.getRedYellowGreenState(self.tls)
        return _code(state[self.link]), self.left()

    def left(self) -> float:
        """Seconds to the signal's next switch."""
        left = self.api.trafficlight.getNextSwitch(self.tls) - self.api.simulation.getTime()
        return max(left, 0.0)

    def preempt(self, emv_x: float, emv_present: bool) -> None:
        """Pre-emption, once per step before SUMO advances (``preempt_distance`` > 0)."""
        cfg = self.config
        coming = emv_present and emv_x < cfg.road_length
        self.preempted = coming and cfg.road_length - emv_x <= cfg.preempt_distance
        if not self.preempted:
            return
        tl = self.api.trafficlight
        k = tl.getPhase(self.tls)
        if k == self.cross_green:
            tl.setPhase(self.tls, self.cross_yellow)  # the cross street's yellow first
        elif k == self.approach_yellow:
            tl.setPhase(self.tls, self.approach_green)
        elif k == self.approach_green and self.left() < HOLD:
            tl.setPhaseDuration(self.tls, HOLD)
