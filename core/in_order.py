"""Jobs run on worker threads beside the caller, their results handed back in order.

Segmentation's propagation is a chain (each frame starts from the last), but each frame's
finishing step (the edge cut at the finer scale) needs nothing from later frames. OpenCV
releases Python's lock while it works, so on a machine with a second core that step of one
frame runs while the next frame is propagated, without changing a pixel of the results.
"""

from collections import deque
from concurrent.futures import ThreadPoolExecutor


class InOrder:
    """Queue of jobs (functions of no argument) whose results come out in the order given.

    With `parallel` False every job runs when it is added, on the caller's thread. Otherwise
    they run on `workers` threads, and at most `depth` results wait to be taken (so memory is
    bounded by what `depth` jobs hold). Use as a context manager: leaving it waits for the jobs
    running (a job cannot be interrupted half way) and drops the ones not started.
    """

    def __init__(self, parallel, workers=1, depth=2):
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="contour_mocap") if parallel else None
        self._depth = depth
        self._waiting = deque()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._waiting.clear()

    def add(self, job):
        """Queue `job`; it runs now when there is no worker."""
        if self._pool is None:
            self._waiting.append(_Done(job()))
        else:
            self._waiting.append(self._pool.submit(job))

    def add_result(self, result):
        """Queue a result that needs no work, in its turn with the jobs before it."""
        self._waiting.append(_Done(result))

    def ready(self):
        """Yield the oldest results while more than `depth` wait (all of them without a worker)."""
        keep = 0 if self._pool is None else self._depth
        while len(self._waiting) > keep:
            yield self._waiting.popleft().result()

    def drain(self):
        """Yield every waiting result, in order (a job's error is raised in its turn)."""
        while self._waiting:
            yield self._waiting.popleft().result()


class _Done:
    """A result already made, read like a finished future."""

    def __init__(self, value):
        self._value = value

    def result(self):
        return self._value
