"""Shared fixtures: hypothesis profile and strategies for poses."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=20, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# Database tests run on SQLite and on a PostgreSQL server the session starts; child processes
# write their output to files and show its tail when a test fails (tests/processes.py).
pytest_plugins = ["tests.db_backends", "tests.processes"]
