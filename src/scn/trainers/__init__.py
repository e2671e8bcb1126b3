"""Trainers behind one contract (``scn.trainers.base``): PPO, ES, and whatever is registered.

``train(RunSpec(...), PPOConfig(), out)`` trains one run; ``train_seeds`` several seeds of one run
(one XLA program for JAX-native envs); ``train_first`` a run's first iterations (``scn verify``);
``trainers()`` lists the registry.
"""

from scn.trainers.base import (
    ProgressInfo,
    RunSpec,
    Summary,
    Trainer,
    get_trainer,
    register,
    train,
    train_first,
    train_seeds,
    trainers,
)

__all__ = ["ProgressInfo", "RunSpec", "Summary", "Trainer", "get_trainer", "register", "train",
           "train_first", "train_seeds", "trainers"]
