"""Fixtures shared across test folders. Helpers live in ``tests.helpers`` and are imported by
their package path (``from tests.helpers.mapping import small_config``); folder-local fixtures
stay in each folder's conftest.py."""

# loc_dataset, loc_map, robot: the localisation and odometry tests share one recording and map.
pytest_plugins = ["tests.helpers.localisation"]
