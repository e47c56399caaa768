"""One segmentation run from a frame source into a mask cache, one frame per step.

Shared by the headless command, the operator's modal loop (one step per timer tick, Esc stops)
and its synchronous path. Masks are staged while the run goes; `finish()` commits what is done
(also after an early stop), `abort()` or any error drops it, so a failed run overwrites nothing;
with `keep_on_error` an error keeps the staged frames for `finish()` (every frame done before it
is whole, the failing one is never written).
"""

import time

from .errors import InputError
from .segment import SegmentSettings, propagate, work_shape_of
from .segment_plate import PlateBuilder

TRANSLATION_FOLDER = "translation"  # masks without the excluded region (e.g. the tail)


class SegmentRun:
    """Segments source frames start..end (inclusive) into `cache`, from the key masks given.

    `keys` maps frame index -> bool mask; the start frame must be one. With `until_next_key`
    the run stops before the next key frame (re-propagating a correction). `store_keys` also
    writes the key masks into the cache's keys folder (the operator's record of corrections).
    `earlier_keys` are (index, mask) of key frames before `start` whose colours still count.
    `keep_on_error`: an error leaves the frames done so far staged, for `finish()` to commit.
    """

    def __init__(self, source, cache, keys, start=0, end=None, settings=SegmentSettings(),
                 excluded=None, until_next_key=False, store_keys=False, earlier_keys=(), keep_on_error=False):
        if len(source) == 0:
            raise InputError("the clip has no frames")
        self.source = source
        self.cache = cache
        self.start = start
        self.end = len(source) - 1 if end is None else min(end, len(source) - 1)
        if self.start < 0 or self.start > self.end:
            raise InputError(f"frame range {start}..{end} is outside the clip's frames 0..{len(source) - 1}")
        if start not in keys:
            raise InputError(f"the start frame {start} has no mask to start from")
        self.total = self.end - self.start + 1
        self.done = 0
        self.flagged = []
        self.reasons = {}
        self._store_keys = store_keys
        self._keep_on_error = keep_on_error
        self._excluded = excluded
        self.background_frames = len(source) if settings.plate else 0  # the plate's pass over the clip
        self.background_read = 0
        self._reading = read_plate(source, settings)

        def results(plate):
            frames = ((index, image) for index, _, image in source.frames(self.start, self.end))
            earlier = ((index, source.read(index), mask) for index, mask in earlier_keys)
            return propagate(frames, keys, settings, excluded=excluded, until_next_key=until_next_key,
                             earlier_keys=earlier, plate=plate)
        self._propagation = results
        self._results = None
        self._started = time.perf_counter()
        cache.begin()

    @property
    def reading_background(self):
        """True while the first pass reads the clip for its background plate."""
        return self._results is None

    @property
    def progress(self):
        """Work done, of `progress_total`: frames read for the plate, then frames segmented."""
        return (self.background_read if self.reading_background else self.background_frames) + self.done

    @property
    def progress_total(self):
        return self.background_frames + self.total

    def step(self):
        """Read one frame for the plate (or, once read, make the plate), or segment one more
        frame; False once the range (or the stretch to the next key) is done."""
        if self._results is None:
            try:
                next(self._reading)
                self.background_read += 1
            except StopIteration as end:
                self._results = self._propagation(end.value)
            return True
        try:
            result = next(self._results, None)
            if result is None:
                return False
            name = self.source.names[result.index]
            self.cache.stage(name, result.mask)
            if result.key and self._store_keys:
                self.cache.stage(name, result.mask, keys=True)
            if self._excluded:
                self.cache.stage(name, result.translation, subfolder=TRANSLATION_FOLDER)
            if result.flagged:
                self.flagged.append(result.index)
                self.reasons[result.index] = result.flag
            self.done += 1
            return True
        except BaseException:
            if self._keep_on_error:
                self._results.close()  # the staged frames stay for finish()
            else:
                self.abort()
            raise

    def finish(self):
        """Commit the finished frames (after an early stop too: frames still being finished on
        worker threads are dropped); returns the run's summary."""
        if self._results is not None:
            self._results.close()
        self.cache.commit()
        seconds = time.perf_counter() - self._started
        return {"frames": self.done, "seconds": round(seconds, 3),
                "fps": round(self.done / seconds, 2) if seconds > 0 else 0.0, "flagged": self.flagged}

    def abort(self):
        if self._results is not None:
            self._results.close()
        self.cache.discard()


def read_plate(source, settings):
    """Read the whole clip for its background plate (all of it: the more background seen, the
    better), yielding once per frame; returns the plate, or None when the settings leave it out
    or the clip has none. A frame that cannot be read leaves it out too; the propagation then
    reports that frame when it reaches it."""
    if not settings.plate:
        return None
    try:
        frame_shape = source.read(0).shape
        builder = PlateBuilder(len(source), work_shape_of(frame_shape, settings))
        for _, _, image in source.frames(reduce=builder.reduce_for(frame_shape)):
            if not builder.add(image):
                return None
            yield
    except InputError:
        return None
    return builder.plate()


def clip_plate(source, settings):
    """The clip's background plate, read in one go (see read_plate)."""
    reading = read_plate(source, settings)
    while True:
        try:
            next(reading)
        except StopIteration as end:
            return end.value
