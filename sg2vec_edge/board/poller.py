"""A reading taken every few milliseconds on a thread (sysfs power monitors, RAPL's
counters, NVML), on a board and on the workstation alike. Python 3.5's standard
library, no f-strings or annotations: a board's copy is this file."""

import threading
import time


class Poller(object):
    """Calls ``read()`` every ``interval_s`` on a thread, stamping each reading with
    ``clock()``: one at ``start()`` and one at ``stop()``, so that windows between them
    are covered at both ends. An error of ``read`` ends the sampling; ``stop()`` raises
    it (a failed reading is never a 0)."""

    def __init__(self, read, interval_s, clock=time.monotonic):
        self.read, self.interval_s, self.clock = read, interval_s, clock
        self.times = []
        self.readings = []
        self.error = None
        self._stop = threading.Event()
        self._thread = None

    def _sample(self):
        self.readings.append(self.read())
        self.times.append(self.clock())

    def _loop(self):
        try:
            while not self._stop.wait(self.interval_s):
                self._sample()
        except BaseException as exc:  # noqa: BLE001 - raised by stop()
            self.error = exc

    def start(self):
        self._sample()
        self._thread = threading.Thread(target=self._loop)
        self._thread.daemon = True
        self._thread.start()

    def alive(self):
        return not self._stop.is_set() and self.error is None

    def stop(self):
        """The readings' stamps and the readings, in order, the last one taken now."""
        self._stop.set()
        if self._thread:
            self._thread.join()
        if self.error:
            raise self.error
        self._sample()
        return self.times, self.readings
