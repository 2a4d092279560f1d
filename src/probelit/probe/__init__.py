"""The light-probe stage: find the mirror ball, unwrap it exactly, fill, recover clipped energy.

    from probelit.probe import capture_environment
    env = capture_environment(decode_8bit(frame_bgr), camera, rig, pose)   # -> Environment

Modules: extract (ball from pose, refinement, rejection), unwrap (exact and fast inverse
mapping), cube (cube-face order and orientation), fill (holes), paper (clipped-energy recovery
from the white paper), capture (the per-frame entry point), formats (ball/angular/cross/equirect
files, ``probelit unwrap``), hdr (exposure brackets).
"""

from probelit.probe.capture import capture_environment
from probelit.probe.environment import Environment, ProbeObservation
from probelit.probe.extract import ProbeRejected, locate_probe

__all__ = ["capture_environment", "Environment", "ProbeObservation", "ProbeRejected", "locate_probe"]
