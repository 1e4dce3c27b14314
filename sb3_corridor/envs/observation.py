"""The observation encoding: one flat ``float32`` vector per agent slot.

Everything a policy may need is packed into a single ``Box`` so that SuperSuit and SB3
handle it without Dict-space special cases; :class:`ObservationLayout` gives the slices.
With ``M = max_vehicles`` padded vehicle rows (row 0 is always the EMV, rows 1.. the
background vehicles in a fixed per-episode order) the vector is, in this order:

=============  =========  ==================================================================
field          size       meaning
=============  =========  ==================================================================
``active``     1          1.0 if this slot holds a CV that is still in the network, else 0.
                          An inactive slot's whole vector is zero and its actions are ignored.
``ego_index``  1          row of the ego vehicle in the padded arrays below (float).
                          -1 (``EXITED_EGO``) in the slot of a CV that has left, with
                          ``exited_slots: team``: that slot keeps ``nodes``, ``raw`` and
                          ``mask`` (the true state) for the critic, all else 0.
``decision``   1          1.0 on the hierarchical planner's decision steps (every
                          ``planner_interval`` env steps from the episode start), else 0;
                          with ``corridor_commit``, ``COMMITTED_DECISION`` (0.75) on a
                          decision step of a slot whose corridor lane is already held.
``strategy``   1          the high-level strategy this slot currently holds (0..3, see
                          ``envs.actions``); 0 with ``action_mode="control"``.
``corridor``   1          the corridor lane this slot currently holds (index); 0 likewise.
``local``      19         the paper's local observation o_i (Sec. III-A), normalised:
                          [dx_EMV/L, dv_EMV/v_lim, dlane_EMV,            (EMV relative to ego)
                          x/L, v/v_lim, lane/lanes, a/a_scale,            (ego)
                          4 x (gap/d_nb, dv/v_lim, exists)]               (neighbours)
                          neighbours: front and back in the ego lane, nearest front and back
                          in an adjacent lane; gap is bumper to bumper; a missing neighbour is
                          [1, 0, 0].
``nodes``      M x 8      the paper's node features x_j (Sec. III-B), row-major:
                          [x/L, y/lane_width, v/v_lim, a/a_scale, lane/lanes, is_CV, is_EMV,
                          |p_j - p_EMV|/L].
``raw``        M x 5      raw quantities for edges: [x (m), y (m from the right road edge),
                          v (m/s), lane (index), length (m)].
``mask``       M          1.0 for a real vehicle row, 0.0 for padding / vehicles gone.
``v2x_age``    1          only with ``v2x`` on: age of the EMV information, (now - send
                          time of the last message received) / ``V2X_AGE_SCALE``, capped at
                          1.0 = no message received yet (then the EMV row is masked out and
                          the local EMV fields are 0).
``incident``   2          only in a scenario with an incident (``incident_vehicles > 0``):
                          what every CV knows of it over V2X (a hazard warning):
                          [lane/lanes, front x/L] of the stopped vehicles; 0 in inactive
                          slots.
``follower``   4          only with two EMVs (``emv_count`` 2): the second EMV while the
                          first leads, as received over V2X: [known, dx/L, dv/v_lim,
                          dlane] relative to the ego (the local EMV fields' form); all 0
                          before its first message and once it leads (it is then row 0).
``junction``   8          only at a junction (``junction``): the EMV's route (its turn one-hot:
                          [right, straight, left], from its V2X messages) and the signal of
                          its movement (V2I: one-hot [red, yellow, green], seconds to the
                          next switch / ``SIGNAL_TIME_SCALE`` capped at 1, pre-empted);
                          0 in inactive slots.
=============  =========  ==================================================================

The global ``state()`` is ``nodes ‖ raw ‖ mask``, identical for every agent, and always
the truth: with ``v2x`` on, each slot's own copy of the EMV fields (``local[0:3]``, node
row 0, the EMV-distance node feature, raw row 0, ``mask[0]``) is what that CV received
(``envs.v2x``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from functools import cached_property
from typing import Any

import numpy as np

from sb3_corridor.envs._kernels import (
    LOCAL_FEATURES,
    LOCAL_OFFSET,
    NODE_FEATURES,
    RAW_FEATURES,
    encode_into,
)
from sb3_corridor.sim.config import OBSERVABLE_VARIANTS, ScenarioConfig
from sb3_corridor.sim.simulation import Snapshot

RAW_X, RAW_Y, RAW_V, RAW_LANE, RAW_LENGTH = range(RAW_FEATURES)
INCIDENT_FEATURES = 2  # [lane / lanes, front x / L] of an incident's stopped vehicles
FOLLOWER_FEATURES = 4  # [known, dx / L, dv / v_lim, dlane] of the second EMV
JUNCTION_FEATURES = 8  # [turn one-hot (3), signal one-hot (3), time to switch, pre-empted]
SIGNAL_TIME_SCALE = 60.0  # [s] a switch this far away or more reads as 1.0
V2X_AGE_SCALE = 10.0  # [s] ages at or above this read as 1.0 (no usable message)
COMMITTED_DECISION = 0.75  # decision field: the strategy is chosen, the corridor is held
EXITED_EGO = -1.0  # ego_index of an exited CV's slot that the critic still values
_HEADER = LOCAL_OFFSET + LOCAL_FEATURES
_PER_VEHICLE = NODE_FEATURES + RAW_FEATURES + 1


@dataclass(frozen=True)
class ObservationLayout:
    """Slices of the flat observation for ``max_vehicles`` padded vehicle rows.

    :param v2x: the observation has the ``v2x_age`` field
    :param incident: the observation has the ``incident`` field
    :param follower: the observation has the ``follower`` field
    :param junction: the observation ends with the ``junction`` field
    """

    max_vehicles: int
    v2x: bool = False
    incident: bool = False
    follower: bool = False
    junction: bool = False

    @classmethod
    def for_scenario(cls, scenario: ScenarioConfig, max_vehicles: int) -> ObservationLayout:
        """The layout of the env's observation on ``scenario`` (a mixture's variant also
        carries the fields of the other variants, zero, so all its variants share one)."""
        extra = scenario.observe_variants
        return cls(
            max_vehicles,
            v2x=scenario.v2x,
            incident=scenario.incident_vehicles > 0 or "incident" in extra,
            follower=scenario.second_emv or "follower" in extra,
            junction=scenario.junction or "junction" in extra,
        )

    @classmethod
    def from_size(cls, size: int) -> ObservationLayout:
        """The layout whose observation has ``size`` entries (``ValueError`` if none).

        The optional fields have 1, 2, 4 and 8 entries, so their total names them, as long
        as it is below one vehicle row's 14 entries: with the three variant fields (14) or
        all four (15: ``congested-mix``) the size reads as one more vehicle row. Such a
        layout must be given explicitly (:meth:`read`, the policies'
        ``observation_layout``); :attr:`size_is_ambiguous` says which ones."""
        m, rest = divmod(size - _HEADER, _PER_VEHICLE)
        if rest > 1 + INCIDENT_FEATURES + FOLLOWER_FEATURES + JUNCTION_FEATURES or m < 1:
            raise ValueError(f"observation of size {size} is not a corridor observation")
        return cls(m, v2x=bool(rest & 1), incident=bool(rest & 2), follower=bool(rest & 4),
                   junction=bool(rest & 8))  # fmt: skip

    @classmethod
    def from_dict(cls, data: Any, size: int | None = None) -> ObservationLayout:
        """The layout :meth:`to_dict` wrote (a model's ``observation_layout``); with
        ``size``, a ``ValueError`` unless its observation has that many entries."""
        names = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or not set(data) <= names or "max_vehicles" not in data:
            raise ValueError(
                f"observation_layout must be a mapping with max_vehicles and any of "
                f"{sorted(names - {'max_vehicles'})}, got {data!r}"
            )
        m = data["max_vehicles"]
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise ValueError(f"observation_layout: max_vehicles must be an integer >= 1, got {m!r}")
        flags = {k: v for k, v in data.items() if k != "max_vehicles"}
        bad = {k: v for k, v in flags.items() if not isinstance(v, bool)}
        if bad:
            raise ValueError(f"observation_layout: {', '.join(bad)} must be true or false")
        layout = cls(m, **flags)
        if size is not None and layout.size != size:
            raise ValueError(
                f"observation_layout {data} has {layout.size} entries, the observation {size}"
            )
        return layout

    @classmethod
    def read(cls, size: int, given: Any = None) -> ObservationLayout:
        """The layout of an observation of ``size`` entries: ``given`` (a :meth:`to_dict`,
        checked against ``size``) where there is one, else :meth:`from_size`."""
        return cls.from_size(size) if given is None else cls.from_dict(given, size)

    def to_dict(self) -> dict[str, Any]:
        """The layout as plain JSON values (what a saved model keeps)."""
        return asdict(self)

    @property
    def size_is_ambiguous(self) -> bool:
        """:meth:`from_size` does not give this layout back from its size."""
        return ObservationLayout.from_size(self.size) != self

    @cached_property
    def active(self) -> slice:
        return slice(0, 1)

    @cached_property
    def ego_index(self) -> slice:
        return slice(1, 2)

    @cached_property
    def decision(self) -> slice:
        return slice(2, 3)

    @cached_property
    def strategy(self) -> slice:
        return slice(3, 4)

    @cached_property
    def corridor(self) -> slice:
        return slice(4, 5)

    @cached_property
    def local(self) -> slice:
        return slice(LOCAL_OFFSET, LOCAL_OFFSET + LOCAL_FEATURES)

    @cached_property
    def nodes(self) -> slice:
        start = self.local.stop
        return slice(start, start + self.max_vehicles * NODE_FEATURES)

    @cached_property
    def raw(self) -> slice:
        start = self.nodes.stop
        return slice(start, start + self.max_vehicles * RAW_FEATURES)

    @cached_property
    def mask(self) -> slice:
        start = self.raw.stop
        return slice(start, start + self.max_vehicles)

    @cached_property
    def shared(self) -> slice:
        """The ego-independent part (``nodes ‖ raw ‖ mask``), equal to ``state()``."""
        return slice(self.nodes.start, self.mask.stop)

    @cached_property
    def v2x_age(self) -> slice:
        """The ``v2x_age`` field (empty slice without ``v2x``)."""
        return slice(self.mask.stop, self.mask.stop + int(self.v2x))

    @cached_property
    def incident_info(self) -> slice:
        """The ``incident`` field (empty slice without an incident)."""
        start = self.v2x_age.stop
        return slice(start, start + INCIDENT_FEATURES * int(self.incident))

    @cached_property
    def follower_info(self) -> slice:
        """The ``follower`` field (empty slice with one EMV)."""
        start = self.incident_info.stop
        return slice(start, start + FOLLOWER_FEATURES * int(self.follower))

    @cached_property
    def junction_info(self) -> slice:
        """The ``junction`` field (empty slice without a junction)."""
        start = self.follower_info.stop
        return slice(start, start + JUNCTION_FEATURES * int(self.junction))

    @cached_property
    def variant(self) -> slice:
        """The scenario variant's fields together (``incident`` ‖ ``follower`` ‖
        ``junction``; empty on the plain scenarios): what the policies join to the slot's
        own context, since the graph's node features do not carry them."""
        return slice(self.v2x_age.stop, self.size)

    @property
    def variant_size(self) -> int:
        return self.variant.stop - self.variant.start

    @property
    def size(self) -> int:
        return self.junction_info.stop

    @property
    def state_size(self) -> int:
        return self.shared.stop - self.shared.start

    def unpack(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Split a batch ``(..., size)`` of observations into named, reshaped fields."""
        lead = obs.shape[:-1]
        m = self.max_vehicles
        return {
            "active": obs[..., self.active][..., 0],
            "ego_index": obs[..., self.ego_index][..., 0],
            "decision": obs[..., self.decision][..., 0],
            "strategy": obs[..., self.strategy][..., 0],
            "corridor": obs[..., self.corridor][..., 0],
            "local": obs[..., self.local],
            "nodes": obs[..., self.nodes].reshape(*lead, m, NODE_FEATURES),
            "raw": obs[..., self.raw].reshape(*lead, m, RAW_FEATURES),
            "mask": obs[..., self.mask],
        }


class ObservationEncoder:
    """Turns a :class:`Snapshot` into per-slot observations and the global state.

    :param scenario: scenario (normalisation constants)
    :param max_vehicles: padded number of vehicle rows M (EMV included)
    :param accel_scale: [m/s^2] normaliser of accelerations
    :param neighbour_range: [m] normaliser (and cap) of neighbour gaps
    """

    def __init__(
        self,
        scenario: ScenarioConfig,
        max_vehicles: int,
        accel_scale: float = 4.0,
        neighbour_range: float = 50.0,
    ) -> None:
        self.scenario = scenario
        self.layout = ObservationLayout.for_scenario(scenario, max_vehicles)
        self.accel_scale = accel_scale
        self.neighbour_range = neighbour_range

    def encode(
        self,
        snap: Snapshot,
        rows: np.ndarray,
        active: np.ndarray,
        n_slots: int,
        plan: tuple[float, np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Observations of all ``n_slots`` agent slots, shape (n_slots, size), and the state.

        :param rows: snapshot row of the CV in each of the first ``len(rows)`` slots
        :param active: bool per CV slot (len(rows)); inactive slots get zeros
        :param plan: (decision flag, held strategy per slot, held corridor per slot)
        """
        cfg, lay = self.scenario, self.layout
        state = np.zeros(lay.state_size, dtype=np.float32)
        obs = np.zeros((n_slots, lay.size), dtype=np.float32)
        encode_into(
            obs, state, snap.x, snap.y, snap.speed, snap.accel, snap.lane, snap.length,
            snap.present, snap.is_cv, np.asarray(rows, dtype=np.int64),
            np.asarray(active, dtype=np.bool_), cfg.road_length, cfg.lane_width,
            cfg.speed_limit, self.accel_scale, cfg.lanes, self.neighbour_range,
            lay.max_vehicles,
        )  # fmt: skip
        if plan is not None:
            on = obs[:, 0]  # the active flag: inactive slots stay all-zero
            decision, strategy, corridor = plan
            obs[:, 2] = decision * on
            obs[:, 3] = strategy * on
            obs[:, 4] = corridor * on
        return obs, state


def junction_features(turn: int, snap: Snapshot) -> np.ndarray:
    """The ``junction`` field's values for the EMV's ``turn`` and the signal in ``snap``."""
    out = np.zeros(JUNCTION_FEATURES, dtype=np.float32)
    out[turn + 1] = 1.0
    out[3 + snap.signal] = 1.0
    out[6] = min(snap.signal_left / SIGNAL_TIME_SCALE, 1.0)
    out[7] = float(snap.preempted)
    return out


VARIANT_FIELDS = OBSERVABLE_VARIANTS  # in their order in the observation


def variant_fields(layout: ObservationLayout) -> tuple[str, ...]:
    """The scenario variant's fields a layout has, in order (``()`` on a plain scenario)."""
    return tuple(k for k in VARIANT_FIELDS if getattr(layout, k))
