"""Helpers shared by the tests: synthetic data, settings and session fixtures, one module per
folder that uses them (``tests.helpers.localisation`` serves localisation and odometry)."""
