"""Shared test settings: one intra-op torch thread for the whole session.

The tests use small tensors, where one thread is faster, and several torch threads on a shared 2-core machine spin
in OpenMP and make steps 10-20x slower.
"""
import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory):
    """An untrained ``full`` checkpoint (width 8, 64x64, seed 0, step 3) for the CLI tests (predict, evaluate)."""
    from mi_lib.checkpoint import build_model, save_checkpoint
    from mi_lib.config.loading import resolve
    d = tmp_path_factory.mktemp("tiny_ckpt")
    cfg = resolve("full", overrides={"model.width": 8, "data.height": 64, "data.width": 64})
    torch.manual_seed(0)
    save_checkpoint(d / "last.pt", build_model(cfg), cfg, step=3)
    return d / "last.pt"


# --- the quick tier: `make unit-fast` = pytest -m "not slow" (make test still runs everything) ---------------------
#: modules that train, run the CLIs end to end, execute notebooks or drive a browser (each test 2-30 s here)
_SLOW_MODULES = {"test_browser.py", "test_course.py", "test_site.py", "test_train.py", "test_overwrite_guards.py", "test_divergence_and_interrupt_guards.py",
                 "test_recipe.py", "test_real_samples.py", "test_own_room.py", "test_demo_bench.py",
                 "test_scale_stage.py", "test_upper_bound.py", "test_shipped.py", "test_device_paths.py"}
#: single tests elsewhere measured above 4 s on the 2-core machine (pytest --durations=0, 2026-12-16)
_SLOW_TESTS = {"test_own_room_scores_a_paired_folder_against_its_depth",
               "test_loading_a_paper_model_needs_no_imagenet_file",
               "test_virtual_views_are_inputs_no_gradient_into_depth_or_earlier_poses",
               "test_euroc_odometry_beside_table_7", "test_script_user_error_is_one_line",
               "test_predict_skips_depth_pngs_and_evaluate_reads_rgbd",
               "test_ablation_table_1_trains_the_scale_network_rows",
               "test_paper_models_start_every_resnet_from_imagenet", "test_train_cli_on_rgbd_and_refusal_as_folder",
               "test_the_tum_clip_in_metres_from_its_poses_or_its_depth", "test_rp_controlled_cli_smoke_run"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = getattr(item, "originalname", None) or item.name
        if item.path.name in _SLOW_MODULES or name in _SLOW_TESTS or item.path.suffix == ".ipynb":
            item.add_marker(pytest.mark.slow)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the test item (tests/test_browser.py's page fixture screenshots a failed test)."""
    rep = (yield).get_result()
    setattr(item, f"rep_{rep.when}", rep)
