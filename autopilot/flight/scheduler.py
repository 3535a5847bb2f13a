"""The control task's schedule: one rule for the autopilot process and the in-process loop.

The control task runs at SCHED_CTRL_HZ of the time it is handed (simulated time in lockstep
and in process): a tick is due at the first sample at or after the next period boundary, to
within :data:`TOLERANCE` (a sample time that rounds a microsecond short still ticks), and the
command is held in between (zero-order hold). Time is an argument; no clock is read here.
"""

from __future__ import annotations

TOLERANCE = 1e-6
"""s: a sample this close before the next tick's time counts as on it."""


class ControlSchedule:
    """When the control task is due.

    Parameters
    ----------
    rate_hz : float
        The task's rate (SCHED_CTRL_HZ); :meth:`ran` takes the rate of each tick, so a
        parameter change takes effect at the next one.
    """

    def __init__(self, rate_hz: float):
        self.rate_hz = float(rate_hz)
        self.next_t = -1.0

    def due(self, t: float) -> bool:
        """Whether the task runs for the sample at time ``t`` (s)."""
        return t >= self.next_t - TOLERANCE

    def ran(self, t: float, rate_hz: float | None = None) -> None:
        """The task ran at ``t``: the next tick is one period on (at ``rate_hz`` if given)."""
        if rate_hz is not None:
            self.rate_hz = float(rate_hz)
        self.next_t = t + 1.0 / self.rate_hz

    def reset(self) -> None:
        """Start again: the next sample ticks (a new flight)."""
        self.next_t = -1.0
