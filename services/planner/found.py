"""When a channel's estimate qualifies as found: the one rule the state machine and the strategies share."""

from __future__ import annotations

from rssiloc.schemas.messages import Estimate

FOUND_TOP_MASS = 0.9  # a found region is one place: its largest piece holds at least this much of the posterior


def is_found(est: Estimate | None, found_radius_m: float) -> bool:
    """An estimate qualifies as found when its 95% radius is within found_radius_m, it is not ambiguous and, where
    it carries a posterior region, one piece of it holds at least FOUND_TOP_MASS (issue 23: decided on the
    posterior, not on the ellipse)."""
    return (est is not None and est.radius95_m is not None and est.radius95_m <= found_radius_m
            and not est.ambiguous and (est.region_top_mass is None or est.region_top_mass >= FOUND_TOP_MASS))
