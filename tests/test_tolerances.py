"""mi_lib.evaluate.tolerances (issue 33): what a value recomputed now may differ from the stored one by, the check's messages,
and that each tolerance stays far below the smallest difference the course reads in the shipped scores."""
import itertools
import json
import math

import numpy as np
import pytest

from mi_lib.evaluate import tolerances as T
from mi_lib.checkpoint import shipped_checkpoint
from mi_lib.lessons import n08_seeds as LS
from mi_lib.evaluate.tolerances import assert_close_to_stored, max_abs_diff

WORLDS = ("walkthrough", "handheld")


def test_a_value_within_the_tolerance_passes():
    assert_close_to_stored(0.2 + 1e-6, 0.2, T.DEPTH_ERROR, "AbsRel")
    assert_close_to_stored({"r1": {"abs_rel": 0.2, "rmse": 0.7}}, {"r1": {"abs_rel": 0.2 - 1e-5, "rmse": 0.7}},
                           T.DEPTH_ERROR, "per room")
    assert_close_to_stored([1.5, 1.2], (1.5 + 5e-5, 1.2), T.POSE_DEGREES, "RPE per seed")


def test_a_value_outside_fails_naming_what_where_and_by_how_much():
    got, want = {"test-000": {"abs_rel": 0.2}, "test-001": {"abs_rel": 0.2 + 1e-4}}, \
                {"test-000": {"abs_rel": 0.2}, "test-001": {"abs_rel": 0.2}}
    with pytest.raises(AssertionError) as e:
        assert_close_to_stored(got, want, T.DEPTH_ERROR, "full, per room")
    msg = str(e.value)
    assert msg.startswith("full, per room at test-001/abs_rel: recomputed 0.2001")
    assert "stored 0.2:" in msg and "off by 0.0001," in msg and "more than the tolerance 2e-05" in msg
    with pytest.raises(AssertionError, match=r"^ATE: recomputed 0\.05, stored 0\.04: off by 0\.01, more than the "
                                             r"tolerance 5e-06$"):
        assert_close_to_stored(0.05, 0.04, T.POSE_METRES, "ATE")


def test_nan_missing_keys_and_lengths_fail():
    with pytest.raises(AssertionError, match="AbsRel: recomputed nan, stored 0.2: off by inf"):
        assert_close_to_stored(float("nan"), 0.2, T.DEPTH_ERROR, "AbsRel")
    with pytest.raises(AssertionError, match=r"per room: keys not on both sides: \['test-002'\]"):
        assert_close_to_stored({"test-001": 0.2}, {"test-001": 0.2, "test-002": 0.3}, T.DEPTH_ERROR, "per room")
    with pytest.raises(AssertionError, match="seeds: 2 values against 3 stored"):
        assert_close_to_stored([0.1, 0.2], [0.1, 0.2, 0.3], T.DEPTH_ERROR, "seeds")


def test_metrics_picks_the_compared_entries():
    got, want = {"ate": 0.05, "rpe_m": 0.04, "rpe_deg": 1.5 + 5e-5}, {"ate": 0.05, "rpe_m": 0.04, "rpe_deg": 1.5}
    assert_close_to_stored(got, want, T.POSE_METRES, "odometry", metrics=("ate", "rpe_m"))
    with pytest.raises(AssertionError, match="odometry at rpe_deg"):
        assert_close_to_stored(got, want, T.POSE_METRES, "odometry")
    rooms = {"r": {"abs_rel": 0.2, "extra": 1.0}}
    assert_close_to_stored(rooms, {"r": {"abs_rel": 0.2}}, T.DEPTH_ERROR, "rooms", metrics=("abs_rel",))
    with pytest.raises(AssertionError, match=r"rooms: keys not on both sides: \['a1'\]"):
        assert_close_to_stored(rooms, {"r": {"abs_rel": 0.2}}, T.DEPTH_ERROR, "rooms", metrics=("abs_rel", "a1"))
    d, where, g, w = max_abs_diff({"a": [1.0, 2.0], "b": [3.0, 4.5]}, {"a": [1.0, 2.0], "b": [3.0, 4.0]})
    assert (d, where, g, w) == (0.5, "b/1", 4.5, 4.0)


def _smallest_gap(values):
    """The smallest non-zero difference between two of ``values`` (an exact tie is a collapsed map: the constant's)."""
    return min(d for a, b in itertools.combinations(values, 2) if (d := abs(a - b)) > 1e-12)


@pytest.mark.parametrize("world", WORLDS)
def test_the_tolerances_stay_far_below_the_gaps_between_the_shipped_rows(world):
    """Rows of the ablation (the shipped seed of each, and the constant) and seeds of a row differ by far more than
    the float noise a tolerance absorbs, so a wrong checkpoint or a retrain still fails the comparison."""
    s = LS.load_seed_scores(world)
    rows = {n: [float(np.mean([e[m] for e in per[0].values()])) for m in ("abs_rel", "rmse", "a1")]
            for n, per in s["per_room"].items()}
    for k, tol in enumerate((T.DEPTH_ERROR, T.DEPTH_ERROR, T.DEPTH_ACCURACY)):
        assert 10 * tol < _smallest_gap([v[k] for v in rows.values()]), (world, k)
    # every seed of every row, AbsRel: the closest two (hand-held monodepth2, 8.9e-5 apart) are still 4x DEPTH_ERROR
    seeds = [float(np.mean([e["abs_rel"] for e in d.values()])) for per in s["per_room"].values() for d in per]
    assert 4 * T.DEPTH_ERROR < _smallest_gap(seeds)
    for metrics, tol in ((("ate", "rpe_m"), T.POSE_METRES), (("rpe_deg",), T.POSE_DEGREES)):
        for m in metrics:
            assert 10 * tol < _smallest_gap([e[m] for per in s["pose"].values() for e in per]), (world, m)
    # a recomputed collapsed row stays collapsed (collapsed_seeds: within 1e-3 of the constant in every room); the
    # tables' last printed digit (AbsRel, ATE 3 decimals, RPE in degrees 2) is 10x coarser than the tolerance at least
    assert max(T.DEPTH_ERROR, T.POSE_METRES) < 5e-4 / 10 and T.POSE_DEGREES < 5e-3 / 10


def test_the_float16_tolerance_is_far_below_the_own_room_models_margin():
    report = json.loads((shipped_checkpoint("own_room_tum").parent / "report.json").read_text())["metrics"]
    margin = report["constant_depth"]["abs_rel"] - report["model"]["abs_rel"]
    assert math.isfinite(margin) and margin > 100 * T.FLOAT16_WEIGHTS
