"""Held-out tables of the studies: batch maps scored as bench.recordings scores the
mapper's (``layer_scores``), the verdict against the raw map (``wins``) and the Markdown
table."""

from __future__ import annotations

import numpy as np

from mrf_occupancy_ros.core.conversions import occupancy_values
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.evaluation.heldout import Beams, beam_agreement

COLUMNS = (
    ("hit_rate", "hit", ".3f"),
    ("hit_rate_slack", "hit (1 cell)", ".3f"),
    ("blocked_rate", "blocked", ".4f"),
    ("unknown_rate", "unknown", ".4f"),
    ("log_loss", "log-loss", ".4f"),
    ("brier", "Brier", ".4f"),
)
"""(key, column label, format) of a held-out table."""


def layer_scores(
    log_odds: np.ndarray, known: np.ndarray, mapper: OnlineMapper, beams: Beams
) -> dict[str, float | int]:
    """Held-out agreement of log-odds ``log_odds`` (and ``known``) on ``mapper``'s lattice, as
    ``scores`` measures a map: trinary rates, scale log-loss and Brier (batch maps)."""
    output = mapper.config.output
    thresholds = {"occupied_thresh": output.occupied_thresh, "free_thresh": output.free_thresh}

    def agreement(mode: str) -> dict[str, float | int]:
        values = occupancy_values(log_odds, known, mode, **thresholds)
        return beam_agreement(values, mapper.origin, mapper.resolution, beams, **thresholds).as_dict()

    probabilities = agreement("scale")
    return agreement("trinary") | {key: probabilities[key] for key in ("log_loss", "brier")}


def wins(score: dict[str, float], raw: dict[str, float]) -> bool:
    """Whether a map beats the raw one on held-out beams: hit rate >= raw and blocked rate
    <= raw, one of them strictly, and a lower log-loss."""
    hit, blocked = score["hit_rate"], score["blocked_rate"]
    no_worse = hit >= raw["hit_rate"] and blocked <= raw["blocked_rate"]
    strictly = hit > raw["hit_rate"] or blocked < raw["blocked_rate"]
    return no_worse and strictly and score["log_loss"] < raw["log_loss"]


def table(results: dict[str, dict[str, dict[str, float]]], labels: tuple[str, ...]) -> list[str]:
    """A Markdown table, one row per source and map (``results``: source -> label -> score);
    the last column says whether a filtered map beats the raw one (wins)."""
    header = ["source", "map", *(label for _, label, _ in COLUMNS), "beats raw"]
    lines = [f"| {' | '.join(header)} |", f"|{'---|' * len(header)}"]
    for name, maps in results.items():
        for label in labels:
            if label not in maps:
                continue
            score = maps[label]
            verdict = "" if label == "raw" else ("yes" if wins(score, maps["raw"]) else "no")
            cells = [f"{score[key]:{spec}}" for key, _, spec in COLUMNS]
            lines.append(f"| {name} | {label} | {' | '.join(cells)} | {verdict} |")
    return lines
