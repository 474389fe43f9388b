"""JSON-safe numbers for the summaries the numerics write (sitl.campaign.metrics, sitl.campaign.bound_sums)."""

from __future__ import annotations

import numpy as np


def number(v):
    """v as a JSON number: a float, None for NaN or infinity (JSON has neither); bool and None as they are."""
    if isinstance(v, (bool, type(None))):
        return v
    return float(v) if np.isfinite(v) else None
