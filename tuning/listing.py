"""The text of ``tuning list``: every registered tuner with its options, every objective."""

from __future__ import annotations

from tuning.objectives import OBJECTIVES
from tuning.tuners import TUNERS
from tuning.tuners._base import summary


def listing() -> str:
    """What ``tuning list`` prints."""
    lines = ["tuners:"]
    for name, factory in TUNERS:
        lines.append(f"  {name:<18} {summary(factory)}")
    lines.append("objectives:")
    for name, obj in OBJECTIVES:
        lines.append(f"  {name:<18} {obj.summary}")
    return "\n".join(lines)
