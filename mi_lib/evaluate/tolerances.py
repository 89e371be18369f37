"""How close a value recomputed now must come to the one a shipped file stored (issue 33).

A score recomputed from a shipped checkpoint is not bit-for-bit the number stored beside it
(``mi_lib/checkpoints/seeds/*/ablation_seeds.json``, ``own_room_tum/report.json``): float32 sums come out slightly
different when they are added up in another order, and the order depends on the machine. oneDNN, which runs
PyTorch's CPU convolutions, picks its kernels by the CPU's instruction set (AVX-512, AVX2, SSE4.1: each blocks and
accumulates differently); ATen's own vectorised kernels (reductions, element-wise ops) do the same by
``ATEN_CPU_CAPABILITY``; and more than one torch thread splits a sum into partial sums. The stored numbers came from
one machine; on another one the same checkpoint scores about 1e-6 apart, so an exact match or a ``< 1e-6`` check
fails on a CPU other than the one that wrote the file. Each tolerance below is such a spread measured, times a
margin of 10-50, and stays far below any difference the course reads (two rows or two seeds of the ablation, the
third decimal of a printed table): a retrain, another checkpoint or a scoring bug still fails.

Measured on a 2-core AMD EPYC (AVX-512), torch 2.14.1: every shipped ablation row of both worlds re-scored on the
seed files' 32 rooms x 10 frames and 4 pose sequences, and ``own_room_tum`` on its clip, under each of
``DNNL_MAX_CPU_ISA=AVX2``, ``DNNL_MAX_CPU_ISA=SSE41``, ``ATEN_CPU_CAPABILITY=default``, ``ATEN_CPU_CAPABILITY=avx2``
and 2 torch threads instead of 1, the largest ``|recomputed - stored|`` over rows, rooms and variants, e.g.::

    DNNL_MAX_CPU_ISA=SSE41 OMP_NUM_THREADS=1 python -m pytest -q tests/test_seeds_shipped.py tests/test_tolerances.py

and the notebooks under nbval with the same variables (``--nbval --nbval-current-env --nbval-sanitize-with
notebooks/sanitize.cfg notebooks/``). The default run of that machine is itself one of these variants: it differs
from the stored files by as much as they do.

A training run carries such a difference on: after 60-100 optimiser steps it shows in the second or third decimal
(or decides whether notebook 10's ``init_depth 0.0`` run collapses), so the notebook cells that print a live run's
result are not output-compared (``# NBVAL_IGNORE_OUTPUT``); the check cells after them assert with margins.
"""
import math

#: AbsRel, SqRel, RMSE, RMSE log (absolute; metres for the RMSE) recomputed from a shipped checkpoint, per room or
#: averaged. Measured: up to 1.6e-6 (SqRel), 1.4e-6 (RMSE, DNNL_MAX_CPU_ISA=AVX2), 4.8e-7 (AbsRel); 2e-5 is 12-40x
#: that, and 4x below the closest two seeds of a row (AbsRel 8.9e-5 apart, hand-held monodepth2), 25x below the
#: 5e-4 that a 3-decimal table rounds away.
DEPTH_ERROR = 2e-5

#: d1, d2, d3 (the share of pixels within 1.25, 1.25^2, 1.25^3 of the GT): a count, so a pixel whose ratio lies on
#: the threshold flips it by one pixel, 2.0e-5 of a room's 10 frames (measured: exactly one pixel, under
#: DNNL_MAX_CPU_ISA=AVX2, SSE41 and ATEN_CPU_CAPABILITY=default, and even by default). 2e-4 allows 10 pixels, and
#: stays 19x below the closest two shipped rows (walkthrough d1 3.8e-3 apart).
DEPTH_ACCURACY = 2e-4

#: ATE and RPE translation (metres) of the odometry recomputed from a shipped pose network. Measured: up to 2.1e-7
#: (ATE, DNNL_MAX_CPU_ISA=AVX2); 5e-6 is 24x that and 20x below the closest two seeds (hand-held RPE 1.03e-4 m).
POSE_METRES = 5e-6

#: RPE rotation (degrees per frame): the angle of a near-identity rotation, arccos of a number close to 1, so it
#: carries more of the float32 noise. Measured: up to 5.3e-6 deg (ATEN_CPU_CAPABILITY=default; 4.1e-6 by default);
#: 1e-4 is 19x that and 55x below the closest two seeds (walkthrough monodepth2, 5.5e-3 deg apart).
POSE_DEGREES = 1e-4

#: A depth score recomputed from a shipped float16 model (``export_checkpoint``) against the float32 score its
#: report recorded before the export. Measured on ``own_room_tum``: 2.5e-5 (d1, one pixel in 16 frames), 4.7e-6
#: (RMSE log), 4.0e-6 (RMSE), 7e-8 (AbsRel), the same under every variant above (they add < 1e-8). 5e-4 is 20x the
#: largest, and 100x below the shipped model's margin over the constant depth (AbsRel 0.125 vs 0.176).
FLOAT16_WEIGHTS = 5e-4

#: The input dependence (a ratio of per-pixel spreads, :func:`mi_lib.evaluate.diagnose.input_dependence`) recomputed
#: from a float16 export against its float32 run's stored figure. Measured on the four ``geometry_<row>``
#: checkpoints: 5.9e-5, 3.8e-4, 2.3e-4, 5.1e-4 (the same at 1 and 2 threads); 2.5e-3 is 5x the largest, and 100x below
#: the 0.25 that separates a network reading its image from one map for every image.
FLOAT16_SPREAD = 2.5e-3


def max_abs_diff(got, want, metrics=None):
    """The largest ``|got - want|`` over two numbers or two equally keyed dicts/lists of them (nested), as
    ``(difference, where, got value, stored value)``; ``where`` is the key path, e.g. ``"test-003/abs_rel"``.
    ``metrics``: compare only these keys of the innermost dicts. Different keys or lengths raise AssertionError;
    a NaN on either side counts as an infinite difference."""
    if isinstance(got, dict) or isinstance(want, dict):
        if not (isinstance(got, dict) and isinstance(want, dict)):
            raise AssertionError(f"a dict against a {type(want if isinstance(got, dict) else got).__name__}")
        if metrics is not None and all(not isinstance(v, (dict, list, tuple)) for v in want.values()):
            keys = list(metrics)
            missing = [k for k in keys if k not in got or k not in want]
        else:
            keys = list(want)
            missing = sorted(set(got) ^ set(want), key=str)
        if missing:
            raise AssertionError(f"keys not on both sides: {missing}")
        pairs = [(str(k), got[k], want[k]) for k in keys]
    elif isinstance(got, (list, tuple)) or isinstance(want, (list, tuple)):
        if len(got) != len(want):
            raise AssertionError(f"{len(got)} values against {len(want)} stored")
        pairs = [(str(i), g, w) for i, (g, w) in enumerate(zip(got, want))]
    else:
        g, w = float(got), float(want)
        d = abs(g - w)
        return (math.inf if math.isnan(d) else d), "", g, w
    best = (0.0, "", math.nan, math.nan)
    for name, g, w in pairs:
        d, where, gv, wv = max_abs_diff(g, w, metrics)
        if d > best[0] or not best[1]:
            best = (d, f"{name}/{where}" if where else name, gv, wv)
    return best


def assert_close_to_stored(got, want, tol, what, metrics=None):
    """Fail unless every recomputed number in ``got`` is within ``tol`` (absolute) of the stored one in ``want``
    (numbers, or equally keyed dicts/lists of them; ``metrics``: only these keys of the innermost dicts). The
    message names ``what``, where, both values and by how much."""
    try:
        d, where, g, w = max_abs_diff(got, want, metrics)
    except AssertionError as e:
        raise AssertionError(f"{what}: {e}") from None
    if not d <= tol:
        at = f" at {where}" if where else ""
        raise AssertionError(f"{what}{at}: recomputed {g!r}, stored {w!r}: off by {d:.3g}, "
                             f"more than the tolerance {tol:g}")
