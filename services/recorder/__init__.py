"""Bus recorder: every message on ``skytether/v1/**`` into MCAP (docs/recorder.md)."""

from services.recorder.core import Recorder, RecorderStats
from services.recorder.run import DEFAULT_MAX_MB, RecorderSettings, run_recorder

__all__ = ["DEFAULT_MAX_MB", "Recorder", "RecorderSettings", "RecorderStats", "run_recorder"]
