"""Trainers behind one contract (``scn.trainers.base``): PPO, ES, and whatever is registered.

``train(RunSpec(...), PPOConfig(), out)`` trains one run; ``trainers()`` lists the registry.
"""

from scn.trainers.base import (
    ProgressInfo,
    RunSpec,
    Summary,
    Trainer,
    get_trainer,
    register,
    train,
    trainers,
)

__all__ = ["ProgressInfo", "RunSpec", "Summary", "Trainer", "get_trainer", "register", "train",
           "trainers"]
