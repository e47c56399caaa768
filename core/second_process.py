"""A second Python process for the tracker's independent work, so a run uses two cores.

Within one frame the silhouette tracker has work that does not depend on the frame's own fit:
the beam's branch track starts from the last frame's state, and each frame's other leg
labellings are read only when the run ends (core.leg_labels). Threads cannot run that work
alongside: the tracker is many small numpy calls, which hold Python's lock (two replays on two
threads took longer than one after the other). A second process can. It runs the same
functions on the same inputs, so it returns the same values, up to rounding where numpy's
vector loops start on other memory alignments (1e-14 on a pose).

The process is the running Python's own interpreter (`sys.executable`: Blender's bundled one
inside Blender) with this package loaded by path under its own name, so the functions and
objects pickled on one side resolve on the other. Calls go over its standard input and replies
come back over its standard output, each pickled; threads on both sides read and write them as
they come, so neither side waits on a full pipe. The process ends when its input closes:
`close()`, or the parent's exit.
"""

import collections
import json
import os
import pickle
import queue
import subprocess
import sys
import threading
import weakref

# this package's name and folder (e.g. "contour_mocap", or "bl_ext.user_default.contour_mocap" when
# Blender installed it as an extension)
PACKAGE = __name__.rsplit(".", 2)[0]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Run by the second process: the package's parents as empty packages (Blender makes them), the
# package by path (its __init__ imports nothing from Blender), then the call loop.
_BOOT = """
import importlib.util, json, os, sys, types
paths, package, root = json.loads(sys.argv[1])
sys.path[:] = paths
parts = package.split(".")
for k in range(1, len(parts)):
    name = ".".join(parts[:k])
    if name not in sys.modules:
        module = types.ModuleType(name)
        module.__path__ = []
        sys.modules[name] = module
spec = importlib.util.spec_from_file_location(package, os.path.join(root, "__init__.py"),
                                              submodule_search_locations=[root])
sys.modules[package] = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sys.modules[package])
importlib.import_module(package + ".core.second_process").serve()
"""


class SecondProcessError(RuntimeError):
    """The second process could not run a call (it failed, or it stopped): not the user's input."""


def _send(stream, message):
    """Pickled whole before any of it is written: a message that cannot be pickled leaves the
    stream as it was."""
    stream.write(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))
    stream.flush()


def serve():
    """The second process's loop: (ticket, urgent, pickled (function, args)) in, (ticket, ok,
    value) out; urgent calls go first (the parent waits for them within the frame; the others
    only at the run's end). Its own prints go to standard error, so they cannot break the
    replies."""
    import cv2

    cv2.setNumThreads(1)        # the other core is the parent's
    calls = os.fdopen(0, "rb")
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    waiting = queue.PriorityQueue()

    def read():
        while True:
            try:
                ticket, urgent, call = pickle.load(calls)
            except EOFError:        # the parent closed the calls (or ended): stop, whatever is left
                waiting.put((-1, 0, None))
                return
            waiting.put((0 if urgent else 1, ticket, call))

    threading.Thread(target=read, daemon=True).start()
    kept = {}
    while (call := waiting.get())[2] is not None:
        _, ticket, call = call
        try:
            function, args = pickle.loads(call)     # here, so that what fails to load is this call's error
            if function is None:           # args: {key: object} to keep for later calls
                kept.update(args)
                value = None
            else:
                value = function(*(kept[a.key] if isinstance(a, Kept) else a for a in args))
            _send(replies, (ticket, True, value))
        except Exception as error:
            _send(replies, (ticket, False, f"{type(error).__name__}: {error}"))


class Kept:
    """Stands in a call for an object the second process already holds."""

    def __init__(self, key):
        self.key = key


class Pending:
    """A call's reply to come; `value()` waits for it (and keeps it: asked again, it answers
    the same)."""

    _UNSET = object()

    def __init__(self, process, ticket):
        self._process, self._ticket, self._value = process, ticket, Pending._UNSET

    def value(self):
        if self._value is Pending._UNSET:
            self._value = self._process.reply(self._ticket)
        return self._value


def resolved(value):
    """`value`, or what it stands for if it is a Pending."""
    return value.value() if isinstance(value, Pending) else value


def _write(stream, outbox):
    """The parent's writer thread: what `_call` queued, in order, so that no call waits on a
    full pipe (the model's, sent while the process still imports). None closes the stream."""
    while (data := outbox.get()) is not None:
        try:
            stream.write(data)
            stream.flush()
        except (OSError, ValueError):       # the process ended: its reader reports it
            break
    try:
        stream.close()
    except OSError:
        pass


def _stop(process, outbox):
    outbox.put(None)
    try:
        process.wait(timeout=5)
    except subprocess.TimeoutExpired:
        process.kill()


class _Replies:
    """Replies as they arrive, by ticket, filled by a reader thread (which holds this, not the
    SecondProcess, so a process nobody holds is collected and ended)."""

    def __init__(self):
        self.arrived = threading.Condition()
        self.values, self.ended = {}, None

    def read(self, stream, process):
        while True:
            try:
                ticket, ok, value = pickle.load(stream)
            except Exception:       # the process ended (or wrote something that is not a reply)
                try:
                    code = process.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    code = "none yet"
                with self.arrived:
                    self.ended = code
                    self.arrived.notify_all()
                return
            with self.arrived:
                self.values[ticket] = (ok, value)
                self.arrived.notify_all()

    def take(self, ticket):
        with self.arrived:
            while ticket not in self.values:
                if self.ended is not None:
                    raise SecondProcessError(f"the second process stopped (exit code {self.ended}) before it replied")
                self.arrived.wait()
            ok, value = self.values.pop(ticket)
        if not ok:
            raise SecondProcessError(f"in the second process: {value}")
        return value


class SecondProcess:
    """The running second process. `keep(obj)` sends an object once (the model); `submit(f,
    *args)` runs f(*args) there and returns a Pending; `close()` ends it."""

    def __init__(self):
        flags = getattr(subprocess, "CREATE_NO_WINDOW", 0)
        environment = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        self._process = subprocess.Popen(
            [sys.executable, "-c", _BOOT, json.dumps([list(sys.path), PACKAGE, ROOT])],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=environment, creationflags=flags)
        self._outbox = queue.Queue()
        self._replies, self._kept, self._next = _Replies(), {}, 0
        self.submitted = collections.Counter()     # calls sent, by function name
        # neither thread holds self, so a process nobody holds is collected and ended
        threading.Thread(target=self._replies.read, args=(self._process.stdout, self._process), daemon=True).start()
        threading.Thread(target=_write, args=(self._process.stdin, self._outbox), daemon=True).start()
        self._finalizer = weakref.finalize(self, _stop, self._process, self._outbox)

    def _call(self, function, args, urgent=False):
        if not self._finalizer.alive or self._replies.ended is not None:
            raise SecondProcessError("the second process does not take calls any more (it was closed or it stopped)")
        ticket, self._next = self._next, self._next + 1
        call = pickle.dumps((function, args), protocol=pickle.HIGHEST_PROTOCOL)    # the ticket and priority read apart
        self._outbox.put(pickle.dumps((ticket, urgent, call), protocol=pickle.HIGHEST_PROTOCOL))
        return Pending(self, ticket)

    def keep(self, obj):
        """Send `obj` once; later calls pass it by reference. Returns the Pending of its
        arrival (whose value() says the process is up)."""
        key = len(self._kept)
        self._kept[id(obj)] = (Kept(key), obj)
        return self._call(None, {key: obj}, urgent=True)

    def submit(self, function, *args, urgent=False):
        """Run function(*args) in the second process (a module-level function of this package);
        `urgent` ones before the others waiting there."""
        sent = tuple(self._kept[id(a)][0] if id(a) in self._kept and self._kept[id(a)][1] is a else a
                     for a in args)
        self.submitted[function.__name__] += 1
        return self._call(function, sent, urgent)

    def reply(self, ticket):
        """The reply to call `ticket`, waited for; raises SecondProcessError if the call failed
        there or the process ended first."""
        return self._replies.take(ticket)

    def close(self):
        self._finalizer()


class Starting:
    """A second process on its way up: `ready()` waits until it holds what it was given and
    returns it, or None if it could not start (the caller then does the work itself). Starting
    it early lets its imports overlap the caller's own preparation."""

    def __init__(self, kept):
        self._process, self._arrivals = None, []
        # one core: nothing to run alongside; an interpreter that is not Python's (a Blender
        # built on the system's Python may report its own binary) cannot run the loop
        if (os.cpu_count() or 1) < 2 or not os.path.basename(sys.executable or "").lower().startswith("python"):
            return
        try:
            self._process = SecondProcess()
            self._arrivals = [self._process.keep(obj) for obj in kept]
        except (OSError, SecondProcessError):
            self.close()

    def ready(self):
        try:
            for arrival in self._arrivals:
                arrival.value()
        except SecondProcessError:
            self.close()
        self._arrivals = []
        return self._process

    def close(self):
        if self._process is not None:
            self._process.close()
            self._process = None


def start(*kept):
    """A Starting second process that will hold `kept` (the model)."""
    return Starting(kept)
