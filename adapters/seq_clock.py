"""The IMU's time from its frame counter: ``t0 + n / rate``, the offset following receive times.

Serial and network delivery add jitter to a frame's receive time; the sensor's own counter
does not. :class:`SeqClock` dates the ``n``-th frame (``n`` the unwrapped count) at the
nominal rate and lets the offset follow the receive times slowly, so the jitter is averaged
away while a slow oscillator drift, and a step of the host clock, are followed.
"""

from __future__ import annotations


class SeqClock:
    """Date frames from their unwrapped count at the nominal rate, following receive times.

    ``t = t0 + n / rate``; the offset ``t0`` starts as the mean of the first receive times and
    then follows them with gain ``gain`` per frame (time constant ``1 / (gain rate)``), so
    serial or network jitter is averaged away while a slow oscillator drift is followed; each
    residual is clipped to ``max(2 / rate, 5 ms)`` so one late frame moves it little. When
    the receive times sit more than ``step_s`` away from the prediction, on the same side and
    consistently, for ``step_frames`` frames in a row, the host clock has stepped: the clock
    restarts from the current receive time and ``resets`` counts it.
    """

    def __init__(
        self,
        rate_hz: float,
        gain: float = 0.01,
        step_s: float | None = None,
        step_frames: int | None = None,
    ) -> None:
        self.rate_hz = float(rate_hz)
        self.gain = gain
        self.step_s = step_s if step_s is not None else max(0.2, 5.0 / rate_hz)
        self.step_frames = step_frames if step_frames is not None else max(3, int(0.25 * rate_hz))
        self.clip_s = max(2.0 / rate_hz, 0.005)
        self.resets = 0
        self._t0: float | None = None
        self._k = 0
        self._run: list[float] = []

    def reset(self) -> None:
        """Forget the offset (the next frame starts a new clock)."""
        self._t0 = None
        self._k = 0
        self._run = []

    def date(self, n: int, t_rx: float) -> float:
        """Return the smoothed time of frame ``n`` received at ``t_rx``."""
        nominal = n / self.rate_hz
        t0 = self._t0
        if t0 is None:
            self._t0 = t_rx - nominal
            self._k = 1
            return t_rx
        r = t_rx - (t0 + nominal)
        if abs(r) > self.step_s:
            run = self._run
            if run and (run[0] > 0) != (r > 0):
                run.clear()
            run.append(r)
            if len(run) >= self.step_frames:
                if max(run) - min(run) < 0.5 * self.step_s:
                    self.resets += 1
                    self._t0 = t_rx - nominal
                    self._k = 1
                    self._run = []
                    return t_rx
                del run[0]
            return t0 + nominal
        if self._run:
            self._run.clear()
        k = self._k = self._k + 1
        # t0 += max(gain, 1 / k) * clip(r), the conditionals being what max and min return
        g = 1.0 / k
        gain = self.gain
        g = g if g > gain else gain
        c = self.clip_s
        r = r if r < c else c
        c = -c
        t0 += g * (r if r > c else c)
        self._t0 = t0
        return t0 + nominal
