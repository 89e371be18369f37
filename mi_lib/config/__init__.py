"""Typed configuration with the paper's defaults (Sec. 4 "Implementation Details"), named presets, YAML files.

``Config`` holds three dataclasses: ``model`` (architecture switches of the ablation tables), ``train`` (optimiser,
loss weights, budget) and ``data`` (source, resolution, synthetic-world options). Presets and experiment files only
override fields; ``resolve(preset=..., config_file=..., overrides=[...])`` applies them in that order.

What is the paper and what is not, in the type. The top-level fields of each section are the paper's (or
Monodepth2's, where the paper follows it) and the run's plumbing; two sub-sections hold the rest, each default being
the paper's, so ``Config()`` is the paper:

* ``recipe`` (``model.recipe.*``, ``train.recipe.*``): the CPU recipe's switches, which the shipped models use
  (``configs/demo_synthetic.yaml``, ``mi_lib/checkpoints/README.md``);
* ``diagnostics`` (``model.diagnostics.*``, ``train.diagnostics.*``, ``data.diagnostics.*``): knobs of diagnostic
  runs that no shipped config sets (their results, mostly negative, are in ``mi_lib/checkpoints/README.md``).

One spelling per key: a sub-section's field set under its flat name of before the split (``model.init_depth``) is
refused with its name now; configs saved by checkpoints of before the split are migrated when read
(:func:`mi_lib.config.loading.migrate_saved_config`).

The package, one concept a module (import each name from its module):

* :mod:`mi_lib.config.schema`: the dataclasses and their defaults, ``PRESETS``;
* :mod:`mi_lib.config.loading`: dicts and YAML files (``mi_lib/configs/*.yaml``), dotted-key overrides, ``resolve``;
* :mod:`mi_lib.config.checks`: ``check_config``, the value checks run before anything is written.
"""
