"""The mapper's modes as string enums; their values are the parameter values.

A member equals its string (``FilterMode.GATED == "gated"``), so parameter files, JSON
summaries and state files hold plain strings, and ``Mode.of`` turns a string into a member
with the one error message every caller shows.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Self


class Mode(StrEnum):
    """A choice among named values; ``label`` names it in error messages."""

    @classmethod
    def of(cls, value: str) -> Self:
        """The member whose value is ``value``; ValueError naming the choices otherwise."""
        try:
            return cls(value)
        except ValueError:
            choices = tuple(member.value for member in cls)
            raise ValueError(f"{cls.label()} must be one of {choices}, got {value!r}") from None

    @classmethod
    def label(cls) -> str:
        return "mode"

    @classmethod
    def values(cls) -> tuple[str, ...]:
        """The parameter values, in declaration order."""
        return tuple(member.value for member in cls)


class KernelMode(Mode):
    """Which kernel v_n: the paper's n_v x n_v one, or the exact one cut at 1 - eps mass."""

    PAPER = "paper"
    EXACT = "exact"

    @classmethod
    def label(cls) -> str:
        return "kernel mode"


class FilterMode(Mode):
    """What the filtered (``map``) layer shows (filter_modes)."""

    LINEAR = "linear"
    GATED = "gated"
    EDGE = "edge"

    @classmethod
    def label(cls) -> str:
        return "filter mode"


class OutputMode(Mode):
    """How log-odds become OccupancyGrid values (conversions)."""

    TRINARY = "trinary"
    SCALE = "scale"

    @classmethod
    def label(cls) -> str:
        return "output mode"


class Engine(Mode):
    """Which code runs the per-scan hot path; both give bit-identical maps (engine)."""

    NUMBA = "numba"
    """The compiled kernels once they are loaded (the numpy reference until then)."""
    NUMPY = "numpy"
    """The numpy reference only."""

    @classmethod
    def label(cls) -> str:
        return "engine"
