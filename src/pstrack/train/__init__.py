"""Training (``pstrack train``): the loop (:mod:`~pstrack.train.loop`), its config
(:mod:`~pstrack.train.config`), checkpoints and exact resume (:mod:`~pstrack.train.checkpoint`),
logs (:mod:`~pstrack.train.logs`), samples and augmentation (:mod:`~pstrack.train.datasets`,
:mod:`~pstrack.train.augment`) and DDP (:mod:`~pstrack.train.ddp`).

- :func:`train` runs a :class:`TrainConfig` into a run folder; under ``torchrun`` it trains
  on several processes.
- A finished run is loaded for tracking with :func:`pstrack.runs.load_model`.
"""

from pstrack.train.config import TrainConfig, load_train_config
from pstrack.train.loop import train

__all__ = ["TrainConfig", "train", "load_train_config"]
