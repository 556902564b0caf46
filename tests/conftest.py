"""Fixtures shared across test folders, and the slow tier. Helpers live in ``tests.helpers``
and are imported by their package path (``from tests.helpers.mapping import small_config``);
folder-local fixtures stay in each folder's conftest.py.

Two tiers: ``pytest -m "not slow"`` runs the fast one in a few minutes; plain ``pytest`` (CI,
``scripts/test.sh``) runs both. A test is slow when it is marked ``@pytest.mark.slow`` (it
simulates, trains or rolls out for more than a few seconds) or when it uses one of
``SLOW_FIXTURES``, directly or through another fixture: those record demonstrations, build a
map or train a policy once per session or module.
"""

import pytest

# loc_dataset, loc_map, robot: the localisation, odometry and benchmark tests share one recording
# and map; tiny_q5_local: the bench and benchmark tests share one tiny bench.
pytest_plugins = ["tests.helpers.localisation", "tests.helpers.bench"]

SLOW_FIXTURES = frozenset({
    "loc_dataset", "loc_map",       # tests/helpers/localisation.py: two recorded demos, a map of one
    "dataset", "full_map",          # tests/mapping/conftest.py: two recorded demos, a map of them
    "overfit_run", "overfit_runs",  # tests/policy: ACT, DP and FM trained to overfit
    "tiny",                         # tests/eval/test_slice.py: the tiny pipeline
    "tiny_q5_local",                # tests/helpers/bench.py: the tiny bench
})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if SLOW_FIXTURES.intersection(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
