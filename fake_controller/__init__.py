"""A KUKAVARPROXY-compatible fake controller: asyncio server, typed KRL store, fault injection.

Depends only on ``kvp_client``. See docs/kvp.md.
"""

from fake_controller.faults import FaultPlan
from fake_controller.server import FakeController, WriteRecord, running_in_thread
from fake_controller.store import DeclError, VariableStore

__all__ = [
    "DeclError",
    "FakeController",
    "FaultPlan",
    "VariableStore",
    "WriteRecord",
    "running_in_thread",
]
