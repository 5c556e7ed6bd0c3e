"""In-process simulation: injector -> governor -> plant at 100 Hz without ROS, scalar or batched."""

from .runner import RunRequest, RunResult, make_request, simulate
from .spec import RunSpec

__all__ = ['RunRequest', 'RunResult', 'RunSpec', 'make_request', 'simulate']
