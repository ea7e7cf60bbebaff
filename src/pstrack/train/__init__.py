"""Training the point-supervised detector (``pstrack train``) and loading trained runs.

- :func:`train` runs a :class:`TrainConfig` into a run folder; under ``torchrun`` it trains
  on several processes (DDP, :mod:`pstrack.train.ddp`).
- :func:`load_model` rebuilds a run's detector (eval mode) and returns its config, for the
  tracker; frames must go through :func:`pstrack.data.clips.prepare_image` with the run's
  ``input_size``.
"""

from pstrack.train.trainer import TrainConfig, load_model, load_train_config, train

__all__ = ["TrainConfig", "train", "load_model", "load_train_config"]
