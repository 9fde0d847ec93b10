"""Whether bags mapped together in ``odom`` are separate recordings: each robot run's
odometry starts its own ``odom`` frame, so their maps overlap in a frame that means
something different in each (a shared ``map`` would tie them together)."""

from __future__ import annotations

import math
from itertools import pairwise

from .plan import BagPlan
from .typestore import NS

ODOMETRY_FRAME = "odom"
"""The fixed frame that each run of a robot starts afresh."""
SEPARATE_GAP = 60.0
"""Seconds between one bag's end and the next one's start beyond which they are two runs."""
AT_ZERO = 0.05
"""Metres from the origin within which an odometry (re)starts."""


def _first_odometry(plan: BagPlan) -> tuple[float, float] | None:
    """Position (m) of the first transform from the fixed frame the plan feeds, if any."""
    for _, sample in plan.transforms:
        if sample.parent == plan.fixed_frame:
            return sample.value.translation[0], sample.value.translation[1]
    return None


def separate_recordings(plans: list[BagPlan]) -> str | None:
    """One line when several bags, all mapped in ``odom``, are separate recordings (start
    times far apart, or the odometry of a later one restarting at zero); else None."""
    if len(plans) < 2 or any(plan.fixed_frame != ODOMETRY_FRAME for plan in plans):
        return None
    ordered = sorted(plans, key=lambda plan: plan.start_ns)
    gaps = [(b.start_ns - a.end_ns) / NS for a, b in pairwise(ordered)]
    restarts = [
        plan.path.name
        for plan in ordered[1:]
        if (first := _first_odometry(plan)) is not None and math.hypot(*first) <= AT_ZERO
    ]
    evidence = []
    if max(gaps) > SEPARATE_GAP:
        evidence.append(f"start times up to {_duration(max(gaps))} apart")
    if restarts:
        evidence.append(f"odometry restarting at zero in {', '.join(restarts)}")
    if not evidence:
        return None
    names = ", ".join(plan.path.name for plan in ordered)
    return (
        f"{names} are separate recordings mapped in {ODOMETRY_FRAME} (no shared map; {'; '.join(evidence)}): "
        f"their maps overlap in a frame that means something different in each"
    )


def _duration(seconds: float) -> str:
    """'45 s', '12.5 min', '3.2 h', '2.0 days'."""
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.1f} {unit}"
    return f"{seconds:.0f} s"
