"""Training (MonoIndoor Sec. 3, Eq. 7): the one training step, the run's set-up and files, and the loop.

- :mod:`mi_lib.train.step`: one optimisation step (forward, Eq. 7's total loss, backward, update), used by every
  study, benchmark and check.
- :mod:`mi_lib.train.loop`: :func:`~mi_lib.train.loop.train`, the loop over a config, and the
  ``python -m mi_lib.train`` command.
- :mod:`mi_lib.train.run`, :mod:`mi_lib.train.run_files`, :mod:`mi_lib.train.runlock`, :mod:`mi_lib.train.log`:
  a run's set-up, its folder's files, its lock and its log.
- :mod:`mi_lib.train.schedule`, :mod:`mi_lib.train.device`: learning-rate schedule, device and precision.
"""
