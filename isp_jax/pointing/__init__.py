"""Telescope pointing runs: TPOINT ALTAZ files, TPOINT's linear terms, the alt-az problems.

An alt-azimuth mount is the same two-axis gimbal as an ISP, measured on stars
instead of an autocollimator (issue 7). Azimuth is counted from North here;
TPOINT files count it from South and are converted once, on reading.
"""

from isp_jax.pointing.altaz_kinematic import altaz_kinematic_problem, to_tpoint
from isp_jax.pointing.sky_stats import sky_stats
from isp_jax.pointing.tpoint_file import PointingRun, read_tpoint, south_to_north_azimuth
from isp_jax.pointing.tpoint_terms import (
    DEFAULT_TERMS,
    TPOINT_TERMS,
    corrections,
    parse_terms,
    tpoint_problem,
)

__all__ = [
    "PointingRun",
    "read_tpoint",
    "south_to_north_azimuth",
    "TPOINT_TERMS",
    "DEFAULT_TERMS",
    "parse_terms",
    "corrections",
    "tpoint_problem",
    "altaz_kinematic_problem",
    "to_tpoint",
    "sky_stats",
]
