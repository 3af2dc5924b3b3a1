import numpy as np
import pytest

from afismc.sim.plant import Plant, PlantOptions


@pytest.fixture
def plant():
    return Plant(PlantOptions(), control_period_s=0.001)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# `make test-quick` (pytest -m quick): the fast, wide part of the suite, under a minute on 2 cores:
# the configs and the loader's refusals, the controllers against their oracles, the fuzzy systems,
# the beliefs and the kinematics, the plant, the metrics, one run per robot, the package's layering.
# Every test of these modules is in it but the slow ones named below (they stay in `make test`).
QUICK_MODULES = {"test_api", "test_beliefs", "test_controllers", "test_experiment", "test_fuzzy",
                 "test_kinematics", "test_metrics", "test_plant", "test_references", "test_robots", "test_simulate",
                 "test_puma560", "test_import_effects", "test_oracles", "test_plots"}
NOT_QUICK = {"test_exact_against_skfuzzy", "test_exact_on_other_universe",
             "test_a_two_link_arm_runs_from_its_mjcf_through_the_cli",
             "test_compiled_tick_equals_python_tick_bit_for_bit",
             "test_tuning_improves_on_the_start_with_a_small_budget",
             "test_a_stopped_tuning_resumes_from_its_journal", "test_the_peer_gives_the_compiled_ticks_torques",
             "test_every_module_imports_alone", "test_mujoco_belief_equals_pinocchio_on_an_arm_nobody_modelled",
             "test_a_circle_on_the_full_puma_is_followed_by_its_tool_site", "test_tune_cli",
             "test_compiled_tick_diverges_where_the_python_tick_does"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1]
        if module in QUICK_MODULES and item.originalname not in NOT_QUICK:
            item.add_marker(pytest.mark.quick)


def pytest_configure(config):
    # the command line's malloc setting in the test processes too (afismc.apps.cli.return_freed_memory:
    # a test that loads a big study must not leave the worker unable to fork)
    from afismc.apps.cli import return_freed_memory

    return_freed_memory()
