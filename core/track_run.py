"""Running the tracker over a range of frames, forward or backward, one frame per call.

Blender's modal operator, its background path and the headless commands all drive the same
TrackRun: `step()` tracks one frame and returns it, so a caller can stop between any two frames
(Esc) and keep every finished one. Inputs arrive through callables, so frames, masks and cameras
are streamed, never all held at once.
"""

import inspect
import time
from dataclasses import dataclass, field

import numpy as np

from . import leg_labels, paper_tracker, second_process, silhouette_tracker
from .blas_threads import one_blas_thread
from .errors import InputError
from .fit import silhouette_of
from .metrics import silhouette_iou
from .skeleton import forward_kinematics

# Trackers with the same two entry points: start_tracking(model, basis, mask, P, subject_frame,
# settings) -> state and track_frame(model, state, mask, P, subject_frame, settings) -> a result
# with basis, fit_score, component_valid and state.
# The first is the default: in docs/benchmarks.md the silhouette tracker has the higher
# silhouette IoU on every dataset and the higher PCK on four of five.
SOLVERS = {"silhouette": silhouette_tracker, "paper": paper_tracker}


@dataclass
class TrackedFrame:
    frame: int
    basis: np.ndarray      # (J, 4, 4)
    fit_score: float       # silhouette IoU of the model against the mask
    components_valid: np.ndarray
    doubtful: bool = False   # the tracker's own low-confidence flag, where it has one
    # the leg pairs' other labellings (silhouette tracker; a second_process.Pending while there), until relabel()
    alternatives: object = None


@dataclass
class TrackRun:
    """Track from `start_frame` (whose pose is `start_basis`) over `frames`, in the given order.

    mask_of(frame) -> (H, W) bool; projection_of(frame) -> (3, 4); subject_frame: 4x4 (fixed for
    the run, as the Subject Plane is).
    """
    model: object
    start_frame: int
    start_basis: np.ndarray
    frames: list
    mask_of: object
    projection_of: object
    subject_frame: np.ndarray
    solver: str = "silhouette"
    settings: object = None        # the solver's settings; None takes its defaults
    poor_fit: float = 0.6          # frames whose silhouette IoU is below this are flagged
    pins_of: object = None         # frame -> core.fit.Pin list: bone ends the artist placed (trackers taking pins)
    two_cores: bool = True         # part of each frame's work on a second process (core.second_process)
    _state: object = field(default=None, repr=False)
    _done: list = field(default_factory=list, repr=False)
    core_seconds: float = 0.0      # time spent inside the tracker itself (the rest is I/O and Blender)

    def __post_init__(self):
        self.frames = list(self.frames)
        if self.solver not in SOLVERS:
            raise InputError(f"unknown tracker {self.solver!r}; choose one of {', '.join(SOLVERS)}")
        self._tracker = SOLVERS[self.solver]
        self._options = {} if self.settings is None else {"settings": self.settings}
        self._takes_pins = "pins" in inspect.signature(self._tracker.track_frame).parameters
        # started now, so that its imports overlap the caller's preparation and the first fit
        uses = getattr(self._tracker, "uses_second_process", None)
        helps = self.two_cores and uses is not None and uses(self.settings) and len(self.frames) > 0
        self._starting = second_process.start(self.model) if helps else None
        self._helper = None

    def __len__(self):
        return len(self.frames)

    @property
    def done(self):
        return self._done

    @property
    def helper(self):
        """The second process this run's frames use (core.second_process), or None."""
        return self._helper

    @property
    def finished(self):
        return len(self._done) == len(self.frames)

    def step(self):
        """Track the next frame; returns its TrackedFrame. numpy's BLAS runs on one thread
        meanwhile (core.blas_threads: the tracker's products are too small to gain from more)."""
        with one_blas_thread():
            return self._step()

    def _step(self):
        if self.finished:
            raise InputError("the track run has no frames left")
        if self._state is None:
            mask, P = self._mask(self.start_frame), self.projection_of(self.start_frame)
            starting = time.perf_counter()
            self._state = self._tracker.start_tracking(self.model, self.start_basis, mask, P, self.subject_frame,
                                                       **self._options)
            self.core_seconds += time.perf_counter() - starting
        if self._starting is not None and self._helper is None and self._done:
            # from the second frame on: the first is tracked here while the process starts
            self._helper = self._starting.ready()
            if self._helper is None:        # it could not start: the run goes on here
                self._starting = None
        frame = self.frames[len(self._done)]
        mask, P = self._mask(frame), self.projection_of(frame)
        tracking = time.perf_counter()
        options = dict(self._options)
        if self.pins_of is not None and self._takes_pins:
            options["pins"] = self.pins_of(frame)
        if self._helper is not None:
            options["helper"] = self._helper
        try:
            result = self._tracker.track_frame(self.model, self._state, mask, P, self.subject_frame, **options)
        except second_process.SecondProcessError:
            # the second process failed or stopped: this frame and the rest are tracked here (an
            # error of the tracker itself is raised again, here, with its own type)
            self.close()
            options.pop("helper")
            result = self._tracker.track_frame(self.model, self._state, mask, P, self.subject_frame, **options)
        self.core_seconds += time.perf_counter() - tracking
        self._state = result.state
        tracked = TrackedFrame(frame, result.basis, float(result.fit_score), result.component_valid,
                               bool(getattr(result, "flagged", False)), getattr(result, "alternatives", None))
        self._done.append(tracked)
        return tracked

    def run(self, progress=None, should_stop=None):
        """Track every remaining frame (or until should_stop() is true); returns the finished ones."""
        while not self.finished:
            if should_stop is not None and should_stop():
                break
            self.step()
            if progress is not None:
                progress(len(self._done), len(self.frames))
        return self._done

    def relabel(self):
        """Each leg pair's labelling decided over the finished frames (core.leg_labels), where
        the tracker offered other labellings on every one; the changed frames' poses and fit
        scores (silhouette IoU at full size) are replaced. Once per run: the other labellings
        are dropped, and the second process ends. Returns the changed frames."""
        done = self._done
        offered = bool(done) and all(t.alternatives is not None for t in done)
        try:
            alternatives = [second_process.resolved(t.alternatives) for t in done]
        finally:
            self.close()
            for t in done:
                t.alternatives = None
        if not offered:
            return []
        settings = self.settings if self.settings is not None else silhouette_tracker.SilhouetteTrackerSettings()
        projections = [self.projection_of(t.frame) for t in done]
        bases, changed = leg_labels.relabelled(
            self.model, self.start_basis, self.projection_of(self.start_frame), [t.basis for t in done],
            alternatives, projections, silhouette_tracker.LEG_PAIRS, settings.relabel_data_weight,
            settings.relabel_switch_cost, settings.relabel_largest, settings.relabel_gait_weight)
        scores = {}
        for k in np.flatnonzero(changed):
            mask = self._mask(done[k].frame)
            world = forward_kinematics(self.model.skeleton, bases[k], root=self.model.armature_matrix)
            scores[k] = silhouette_iou(silhouette_of(self.model, world, projections[k], mask.shape), mask)
        for k, score in scores.items():      # only once everything is known: a failure above changes nothing
            done[k].basis, done[k].fit_score = bases[k], score
        return [done[k].frame for k in scores]

    def close(self):
        """End the second process, if the run has one (relabel() does; a run left unrelabelled
        ends it when it is collected, or at exit)."""
        if self._starting is not None:
            self._starting.close()
            self._starting = self._helper = None

    def flagged(self):
        """Frames whose fit is poor or where a leg lost its contour: where the artist should look."""
        return [t.frame for t in self._done
                if t.doubtful or t.fit_score < self.poor_fit or not t.components_valid[2:6].all()]

    def _mask(self, frame):
        mask = np.asarray(self.mask_of(frame), bool)
        if not mask.any():
            raise InputError(f"the subject mask of frame {frame} is empty: the subject is lost there; "
                             "correct the segmentation or stop tracking before it")
        return mask


def neighbouring_range(frame, artist_frames, first, last, limit=None):
    """Frames to re-track from a corrected `frame`: forward up to the next artist frame (not
    included) or `last`, and backward down to the previous one or `first`, each at most `limit`
    frames. Returns (forward, backward) lists, each in tracking order."""
    later = [f for f in artist_frames if f > frame]
    earlier = [f for f in artist_frames if f < frame]
    stop_forward = min(later) - 1 if later else last
    stop_backward = max(earlier) + 1 if earlier else first
    forward = list(range(frame + 1, stop_forward + 1))
    backward = list(range(frame - 1, stop_backward - 1, -1))
    if limit is not None:
        forward, backward = forward[:limit], backward[:limit]
    return forward, backward
