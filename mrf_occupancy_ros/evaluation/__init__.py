"""Scoring maps: truth (ground truth from a world or a grid), metrics (against the truth)
and heldout (held-out beams of a recording, when there is no truth).
"""
