"""SB3 policies for the corridor env: hierarchical GAT and its ablations, by short name.

=============  ======================================  ===============================
name           class                                   env ``action_mode``
=============  ======================================  ===============================
``hier-gat``   :class:`HierGATPolicy` (the method)     ``hierarchical``
``flat-gat``   :class:`FlatGATPolicy` (GNN-Flat)       ``control``
``gcn``        :class:`GCNPolicy`                      ``hierarchical``
``no-edge``    :class:`NoEdgePolicy`                   ``hierarchical``
``mlp``        :class:`MLPPolicy` (w/o graph)          ``hierarchical``
=============  ======================================  ===============================

``PPO(POLICY_ALIASES["hier-gat"], vec_env)``; models load back with ``PPO.load``.
"""

from sb3_corridor.policies.corridor_policy import (
    POLICY_ALIASES,
    CorridorPolicy,
    FlatGATPolicy,
    GCNPolicy,
    HierGATPolicy,
    MLPPolicy,
    NoEdgePolicy,
    action_mode_for,
)
from sb3_corridor.policies.features import LocalObservationExtractor

__all__ = [
    "POLICY_ALIASES",
    "CorridorPolicy",
    "FlatGATPolicy",
    "GCNPolicy",
    "HierGATPolicy",
    "LocalObservationExtractor",
    "MLPPolicy",
    "NoEdgePolicy",
    "action_mode_for",
]
