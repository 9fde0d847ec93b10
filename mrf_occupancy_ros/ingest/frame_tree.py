"""A time-indexed tree of coordinate frames, as tf2 keeps it, without tf2.

Every frame has at most one parent. An edge (parent -> child) is static (one transform,
valid at any time: ``/tf_static``) or a series of stamped transforms (``/tf``) that keeps
``span`` seconds and at most ``capacity`` samples; a sample older than the edge's newest by
more than ``span`` means its clock jumped back, and the edge starts again from it.

A frame F is looked up in a fixed frame R at a time t along the path R -> ... -> F
through their common ancestor. Each dynamic edge on the path is evaluated at t as tf2
does: interpolated between the samples around t (translation linearly, rotation by
slerp), or, outside its samples, the nearest sample if it is within ``tolerance`` seconds.
The result is a 3-D rigid transform; ``planar`` projects it onto the map plane. Stamps are
float seconds, translations metres, rotations unit quaternions (x, y, z, w). The path
between two frames is found once and kept until an edge is made or re-parented: a bag's
/tf adds tens of thousands of samples to the same few edges, and each may be followed by a
lookup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

from ..core.scan import Pose2D
from ..errors import Reason
from .time_series import TimeSeries

MAX_TILT = 0.1
"""Largest angle (rad) between the laser's z axis and the map's (or its opposite, for a
laser mounted upside down): 0.1 rad shortens a projected range by 0.5 %."""


@dataclass(frozen=True)
class Rigid:
    """A rigid transform: unit quaternion ``rotation`` (x, y, z, w), ``translation`` (m)."""

    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def rotate(self, v: tuple[float, float, float]) -> tuple[float, float, float]:
        """The vector ``v`` rotated by this transform's rotation."""
        x, y, z, w = self.rotation
        # v + 2 w (q x v) + 2 q x (q x v), with q the vector part
        cx, cy, cz = y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0]
        dx, dy, dz = y * cz - z * cy, z * cx - x * cz, x * cy - y * cx
        return (v[0] + 2.0 * (w * cx + dx), v[1] + 2.0 * (w * cy + dy), v[2] + 2.0 * (w * cz + dz))

    def compose(self, other: Rigid) -> Rigid:
        """This transform followed by ``other`` expressed in this one's frame."""
        ax, ay, az, aw = self.rotation
        bx, by, bz, bw = other.rotation
        rotation = (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        )
        offset = self.rotate(other.translation)
        translation = tuple(t + o for t, o in zip(self.translation, offset, strict=True))
        return Rigid(translation, rotation)  # type: ignore[arg-type]

    def inverse(self) -> Rigid:
        x, y, z, w = self.rotation
        inverse_rotation = Rigid(rotation=(-x, -y, -z, w))
        tx, ty, tz = inverse_rotation.rotate(self.translation)
        return Rigid((-tx, -ty, -tz), inverse_rotation.rotation)

    def interpolate(self, other: Rigid, fraction: float) -> Rigid:
        """``fraction`` of the way from this transform to ``other`` (slerp in rotation)."""
        translation = tuple(
            a + fraction * (b - a) for a, b in zip(self.translation, other.translation, strict=True)
        )
        return Rigid(translation, _slerp(self.rotation, other.rotation, fraction))  # type: ignore[arg-type]


def _slerp(
    q0: tuple[float, float, float, float], q1: tuple[float, float, float, float], fraction: float
) -> tuple[float, float, float, float]:
    dot = sum(a * b for a, b in zip(q0, q1, strict=True))
    if dot < 0.0:  # the shorter way round
        q1, dot = tuple(-b for b in q1), -dot  # type: ignore[assignment]
    if dot > 0.9995:  # nearly equal: normalised linear interpolation
        mixed = [a + fraction * (b - a) for a, b in zip(q0, q1, strict=True)]
    else:
        theta = math.acos(dot)
        s0 = math.sin((1.0 - fraction) * theta) / math.sin(theta)
        s1 = math.sin(fraction * theta) / math.sin(theta)
        mixed = [s0 * a + s1 * b for a, b in zip(q0, q1, strict=True)]
    norm = math.sqrt(sum(m * m for m in mixed))
    return (mixed[0] / norm, mixed[1] / norm, mixed[2] / norm, mixed[3] / norm)


def planar(transform: Rigid) -> tuple[Pose2D, bool] | str:
    """The laser pose in the map plane and whether its scans are mirrored (the laser is
    upside down: its beams turn clockwise in the map), or NOT_LEVEL."""
    x, y, z, w = transform.rotation
    up = 1.0 - 2.0 * (x * x + y * y)  # z component of the laser's z axis
    if abs(up) < math.cos(MAX_TILT):
        return Reason.NOT_LEVEL
    yaw = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))  # heading of its x axis
    return Pose2D(transform.translation[0], transform.translation[1], yaw), up < 0.0


class _Edge:
    """The transforms of one child frame in its parent: static (one value), or a series."""

    def __init__(self, parent: str, static: bool, span: float, capacity: int):
        self.parent = parent
        self.static = static
        self.series: TimeSeries[Rigid] = TimeSeries(span, capacity)

    def add(self, stamp: float, value: Rigid) -> None:
        if self.static:
            self.series.clear()
        self.series.add(stamp, value)

    def at(self, stamp: float, tolerance: float) -> Rigid | str:
        stamps, values = self.series.stamps, self.series.values
        if self.static:
            return values[0]
        index = self.series.index(stamp)
        if index < len(stamps) and stamps[index] == stamp:
            return values[index]
        if 0 < index < len(stamps):
            t0, t1 = stamps[index - 1], stamps[index]
            return values[index - 1].interpolate(values[index], (stamp - t0) / (t1 - t0))
        nearest = 0 if index == 0 else len(stamps) - 1
        if abs(stamps[nearest] - stamp) <= tolerance:
            return values[nearest]
        return Reason.TF_TOO_OLD if index == 0 else Reason.NO_TRANSFORM

    def covers(self, stamp: float) -> bool:
        newest = self.series.newest
        return self.static or (newest is not None and newest >= stamp)


class FrameTree:
    """Frames and the transforms between them (see the module docstring)."""

    def __init__(self, span: float = 30.0, capacity: int = 10000):
        self.span = span
        self.capacity = capacity
        self._edges: dict[str, _Edge] = {}  # by child frame
        self._paths: dict[tuple[str, str], list[tuple[str, bool]] | None] = {}  # _path_edges, kept

    def __len__(self) -> int:
        """Transforms held, over all edges."""
        return sum(len(edge.series) for edge in self._edges.values())

    def __contains__(self, frame: str) -> bool:
        return frame in self._edges or any(edge.parent == frame for edge in self._edges.values())

    @property
    def edges(self) -> dict[str, tuple[str, bool]]:
        """Parent and static flag of every child frame."""
        return {child: (edge.parent, edge.static) for child, edge in self._edges.items()}

    @property
    def duration(self) -> float:
        """Seconds spanned by the longest dynamic edge kept (0 when there is none)."""
        return max((e.series.duration for e in self._edges.values() if not e.static), default=0.0)

    def moving_spans(self) -> dict[str, tuple[str, int, float | None, float | None]]:
        """Parent, samples held, oldest and newest stamp (s) of every moving edge, by child."""
        return {
            child: (edge.parent, len(edge.series), edge.series.oldest, edge.series.newest)
            for child, edge in self._edges.items()
            if not edge.static
        }

    def set_transform(self, parent: str, child: str, stamp: float, value: Rigid, static: bool) -> bool:
        """Add a transform of ``child`` in ``parent``; False (nothing changed) if it would
        close a loop. A child given a new parent, or switching between static and dynamic,
        starts a new edge."""
        edge = self._edges.get(child)
        if edge is None or edge.parent != parent or edge.static != static:
            if parent == child or child in self._ancestors(parent):
                return False
            edge = self._edges[child] = _Edge(parent, static, self.span, self.capacity)
            self._paths.clear()
        edge.add(stamp, value)
        return True

    def clear(self) -> None:
        self._edges.clear()
        self._paths.clear()

    def root(self, frame: str) -> str:
        """The topmost ancestor of ``frame`` (the frame itself if it has no parent)."""
        return self._ancestors(frame)[-1]

    def chain(self, fixed: str, frame: str) -> list[str] | None:
        """The frames from ``fixed`` to ``frame`` (both included), or None if unconnected."""
        up_from_frame, up_from_fixed = self._ancestors(frame), self._ancestors(fixed)
        common = next((f for f in up_from_frame if f in set(up_from_fixed)), None)
        if common is None:
            return None
        down = up_from_frame[: up_from_frame.index(common)]
        return up_from_fixed[: up_from_fixed.index(common) + 1] + down[::-1]

    def covers(self, fixed: str, frame: str, stamp: float) -> bool:
        """Every edge between the frames has a sample at or after ``stamp`` (so waiting
        longer cannot improve a lookup); False while the frames are not connected."""
        edges = self._path_edges(fixed, frame)
        return edges is not None and all(self._edges[child].covers(stamp) for child, _ in edges)

    def lookup(self, fixed: str, frame: str, stamp: float, tolerance: float) -> Rigid | str:
        """The transform of ``frame`` in ``fixed`` at ``stamp``, or a reason code."""
        edges = self._path_edges(fixed, frame)
        if edges is None:
            return Reason.NOT_CONNECTED
        result = Rigid()
        for child, inverted in edges:
            value = self._edges[child].at(stamp, tolerance)
            if isinstance(value, str):
                return value
            result = result.compose(value.inverse() if inverted else value)
        return result

    def _ancestors(self, frame: str) -> list[str]:
        """``frame``, its parent, its parent's parent, ... up to the root."""
        chain = [frame]
        while (edge := self._edges.get(chain[-1])) is not None:
            chain.append(edge.parent)
        return chain

    def _path_edges(self, fixed: str, frame: str) -> list[tuple[str, bool]] | None:
        """(child frame of each edge, traversed child-to-parent) from ``fixed`` to ``frame``,
        kept until the tree's shape changes (set_transform)."""
        key = (fixed, frame)
        if key in self._paths:
            return self._paths[key]
        frames = self.chain(fixed, frame)
        edges = None
        if frames is not None:
            edges = []
            for a, b in pairwise(frames):
                edge = self._edges.get(b)
                edges.append((b, False) if edge is not None and edge.parent == a else (a, True))
        self._paths[key] = edges
        return edges
