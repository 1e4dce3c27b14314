"""Keep a training's torch threads at its share of the cores while other tools come and go."""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

from sb3_corridor.threads import adapt


class ThreadShare(BaseCallback):
    """Before every update (``on_rollout_end``), re-count the live tools of ours and
    resize torch's intra-op threads (:func:`sb3_corridor.threads.adapt`): a training
    alone on 2 cores updates on 2 threads and drops to 1 when a second tool starts.
    A process with an explicit or worker count is left alone. Each update's count goes to
    the logger as ``time/torch_threads`` (and, with ``verbose``, a change to stdout)."""

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.threads: int | None = None

    def _on_rollout_end(self) -> None:
        n = adapt()
        if n is not None and n != self.threads:
            if self.verbose and self.threads is not None:
                print(f"torch threads: {self.threads} -> {n} (tools of ours running now)")
            self.threads = n
        if self.threads is not None:
            self.logger.record("time/torch_threads", self.threads)

    def _on_step(self) -> bool:
        return True
