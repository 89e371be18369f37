"""Evaluation (MonoIndoor Sec. 4): metrics, the paper's protocols, prediction, point clouds, diagnostics, figures.

- :mod:`mi_lib.evaluate.metrics`: depth errors and accuracies, ATE / RPE (Sec. 4 tables).
- :mod:`mi_lib.evaluate.protocols`: a model on a dataset under a paper protocol, validation during training, and the
  ``python -m mi_lib.evaluate`` command.
- :mod:`mi_lib.evaluate.diagnose`: does a model read its image, does its pose beat standing still.
- :mod:`mi_lib.evaluate.predict`, :mod:`mi_lib.evaluate.pointcloud`, :mod:`mi_lib.evaluate.figures`: depth maps of
  images, point clouds, figures.
- :mod:`mi_lib.evaluate.tolerances`: how closely a recomputed figure must match a stored one.
"""
