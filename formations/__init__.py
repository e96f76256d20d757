"""The Python API of attractor-formations: load and change scenarios, run them, drive a live
run, read recordings (docs/api.md). This module only re-exports; the implementation is in
deploy/ (deploy/api.py)."""

from importlib.metadata import PackageNotFoundError, version

from deploy.api import API_VERSION, load, open, run, scenarios, start
from deploy.live import LiveRun
from deploy.live_inprocess import InProcessLiveRun
from deploy.results import Result
from deploy.scenario import Scenario, ScenarioError
from deploy.supervisor import SupervisorError
from protocol.faults import FaultRule
from protocol.messages import Truth
from recording.reader import RecordingError

try:
    __version__ = version("attractor-formations")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0.0.0"

__all__ = [
    "API_VERSION",
    "FaultRule",
    "InProcessLiveRun",
    "LiveRun",
    "RecordingError",
    "Result",
    "Scenario",
    "ScenarioError",
    "SupervisorError",
    "Truth",
    "__version__",
    "load",
    "open",
    "run",
    "scenarios",
    "start",
]
