"""What a run leaves behind: the executed record (from telemetry), the records folder, plots."""

from gcs_bridge.records.executed import ExecutedRecorder
from gcs_bridge.records.files import RecordsDir, RunSummary
from gcs_bridge.records.plot import plot_energy, plot_plan

__all__ = ["ExecutedRecorder", "RecordsDir", "RunSummary", "plot_energy", "plot_plan"]
