"""Fixtures of the kvp_client tests: async tests run on a fresh event loop and must leave no
tasks or threads behind (shared with tests/fake_controller, see tests/_leakcheck.py)."""

from tests._leakcheck import *  # noqa: F403 (the hook and the autouse fixture)
