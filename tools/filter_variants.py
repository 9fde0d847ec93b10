"""The maps the filter study measures: the kernel (the paper's n_v x n_v, or the exact MAP
kernel) and the filter mode of each."""

from __future__ import annotations

from dataclasses import dataclass

from mrf_occupancy_ros.core.config import FilterConfig
from mrf_occupancy_ros.files.params import Value


@dataclass(frozen=True)
class Variant:
    """One filtered map: the kernel (paper n_v x n_v, or exact) and the filter mode."""

    kernel_mode: str
    size: int
    sigma2: float
    filter_mode: str
    line_test: bool = True  # gated only; without it (the earlier rule) in batch, not a mode of the node

    @property
    def label(self) -> str:
        kernel = f"paper n_v={self.size}" if self.kernel_mode == "paper" else "exact"
        rule = "" if self.line_test else " (no line test)"
        return f"{kernel} σ²={self.sigma2:g} {self.filter_mode}{rule}"

    def params(self) -> dict[str, Value]:
        return {
            "kernel_mode": self.kernel_mode,
            "kernel_size": self.size,
            "sigma2": self.sigma2,
            "filter_mode": self.filter_mode,
        }

    def filter_config(self) -> FilterConfig:
        return FilterConfig(self.kernel_mode, self.size, self.sigma2, filter_mode=self.filter_mode)


PAPER, EXACT = Variant("paper", 3, 0.25, "linear"), Variant("exact", 3, 0.25, "linear")
GATED, EXACT_GATED = Variant("paper", 3, 0.25, "gated"), Variant("exact", 3, 0.25, "gated")
EDGE = Variant("paper", 3, 0.25, "edge")
NO_LINE_TEST = Variant("paper", 3, 0.25, "gated", line_test=False)
HEADLINE = (PAPER, EXACT, GATED, EXACT_GATED, EDGE)
SEED_VARIANTS = (PAPER, GATED, NO_LINE_TEST, EDGE)
SWEEP = (
    *(
        Variant(kernel, size, sigma2, mode)
        for kernel, sizes in (("paper", (3, 5, 7)), ("exact", (3,)))
        for size in sizes
        for sigma2 in (0.1, 0.25, 1.0)
        for mode in ("linear", "gated", "edge")
        if not (kernel == "exact" and mode == "edge")  # its 27 x 27 free-side average: slow in batch
    ),
    NO_LINE_TEST,
)
HELDOUT_SWEEP = tuple(
    Variant("paper", size, sigma2, mode)
    for size in (3, 5)
    for sigma2 in (0.1, 0.25, 1.0)
    for mode in ("linear", "gated", "edge")
)
"""The kernels and modes also asked about held-out beams of the real recordings (batch)."""
