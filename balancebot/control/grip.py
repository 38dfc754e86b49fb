"""Is anybody holding the handle? A strategy's force field (MBA's push) acts on the admittance
whether or not a hand is there; with nobody holding it, nothing resists and the handle runs
(docs/architecture.md#stop-behaviours).

The check: while the strategy's field is at least ``field_min_N``, a measured human force below
``min_force_N`` for ``lost_s`` means the grip is lost; it stays lost (the loop holds) until the
measured force is back at ``min_force_N``, whatever the field does meanwhile (a hold removes
the field, which must not end the hold).
"""

from __future__ import annotations

from balancebot.core.profiles import SafetySection


class GripMonitor:
    """Grip-lost state from the measured human force ‖f‖ and the field's force ‖f_field‖ [N].

    >>> from balancebot.core.profiles import SafetySection
    >>> grip = GripMonitor(SafetySection(grip_min_force_N=2, grip_field_min_N=5, grip_lost_s=0.05))
    >>> [grip.update(0.5, 20.0, t) for t in (0.00, 0.02, 0.04, 0.06)]  # pushing, no hand
    [False, False, False, True]
    >>> grip.update(0.5, 0.0, 0.08)  # the hold removed the field: still lost
    True
    >>> grip.update(15.0, 0.0, 0.10)  # a hand on the handle again
    False
    """

    def __init__(self, safety: SafetySection):
        self.min_force_N = safety.grip_min_force_N
        self.field_min_N = safety.grip_field_min_N
        self.lost_s = safety.grip_lost_s
        self._low_since: float | None = None  # first tick of the present low-force push [s]
        self.lost = False

    def update(self, force_N: float, field_N: float, t: float) -> bool:
        """The state after this tick's ``force_N`` (measured), ``field_N`` (the strategy's)."""
        if force_N >= self.min_force_N:
            self._low_since, self.lost = None, False
        elif not self.lost:
            if field_N < self.field_min_N:
                self._low_since = None
            elif self._low_since is None:
                self._low_since = t
            # 1e-9 s: tick times are float sums, lost_s a whole number of ticks
            self.lost = self._low_since is not None and t - self._low_since >= self.lost_s - 1e-9
        return self.lost
