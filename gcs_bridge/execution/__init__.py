"""Flying the plan: one executor per vehicle, following the active plan's missions."""

from gcs_bridge.execution.base import ExecutionContext, ExecutionError, OnUpload, to_wire
from gcs_bridge.execution.uav import UavExecutor
from gcs_bridge.execution.ugv import UgvExecutor

__all__ = [
    "ExecutionContext",
    "ExecutionError",
    "OnUpload",
    "UavExecutor",
    "UgvExecutor",
    "to_wire",
]
