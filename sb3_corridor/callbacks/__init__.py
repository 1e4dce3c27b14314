"""SB3 callbacks: curriculum, periodic evaluation, resumable checkpoints."""

from sb3_corridor.callbacks.checkpoint import ResumableCheckpoint, read_state
from sb3_corridor.callbacks.curriculum import PAPER_STAGES, CurriculumCallback, Stage
from sb3_corridor.callbacks.evaluation import PeriodicEvaluation

__all__ = [
    "PAPER_STAGES",
    "CurriculumCallback",
    "PeriodicEvaluation",
    "ResumableCheckpoint",
    "Stage",
    "read_state",
]
