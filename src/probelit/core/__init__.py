"""Conventions shared by every stage: frames, units, colour, environment-map and SH layouts.

Everything here is stated once and tested once (tests/test_core_*.py); other stages import it
rather than restating a convention.
"""

from probelit.core.errors import ProbelitError
from probelit.core.types import Camera, MarkerSpec, Pose, ProbeSpec, Rig

__all__ = ["Camera", "MarkerSpec", "Pose", "ProbeSpec", "ProbelitError", "Rig"]
