"""Experiments: each a ``python -m mi_lib.experiments.X`` command over a function the notebooks call too.

ablation (+ statistics: seeds, paired intervals), scale_stage (+ scale_report), upper_bound (supervised and layout
prior references), own_room (+ run_folder: your footage end to end), bench and gpu_check (speed), demo (the main job).
"""
