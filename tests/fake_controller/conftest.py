"""Fixtures of the fake_controller tests: async tests run on a fresh event loop and must leave
no tasks or threads behind (shared with tests/kvp_client, see tests/_leakcheck.py)."""

from tests._leakcheck import *  # noqa: F403 (the hook and the autouse fixture)
