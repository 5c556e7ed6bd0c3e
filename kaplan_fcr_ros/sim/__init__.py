"""In-process simulation: injector -> governor -> plant at 100 Hz without ROS, scalar or batched."""

from .runner import RunRequest, RunResult, make_request, simulate

__all__ = ['RunRequest', 'RunResult', 'make_request', 'simulate']
