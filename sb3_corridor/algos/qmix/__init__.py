from sb3_corridor.algos.qmix.buffer import QMixReplayBuffer, QMixSamples
from sb3_corridor.algos.qmix.policy import QMixer, QMixPolicy
from sb3_corridor.algos.qmix.qmix import QMIX

__all__ = ["QMIX", "QMixPolicy", "QMixReplayBuffer", "QMixSamples", "QMixer"]
