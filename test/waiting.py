"""A bounded wait on a condition outside ROS (a process, a port), shared by the tests."""

import time


def poll(condition, timeout_s: float, step_s: float = 0.05) -> bool:
    """Poll ``condition`` until it is true or ``timeout_s`` passed; return its last value."""
    end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end:
            return bool(condition())
        time.sleep(step_s)
    return True
