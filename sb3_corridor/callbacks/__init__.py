"""SB3 callbacks: curriculum, periodic evaluation, resumable checkpoints, thread share."""

from sb3_corridor.callbacks.checkpoint import ResumableCheckpoint, read_state
from sb3_corridor.callbacks.curriculum import PAPER_STAGES, CurriculumCallback, Stage
from sb3_corridor.callbacks.evaluation import PeriodicEvaluation
from sb3_corridor.callbacks.threads import ThreadShare

__all__ = [
    "PAPER_STAGES",
    "CurriculumCallback",
    "PeriodicEvaluation",
    "ResumableCheckpoint",
    "Stage",
    "ThreadShare",
    "read_state",
]
