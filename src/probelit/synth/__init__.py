"""Synthetic captures of the rig with exact ground truth, ray-cast in NumPy (no OpenGL).

    from probelit.synth import render_frame, default_rig, default_camera, procedural_room_env
    frame = render_frame(default_camera(), default_rig(), pose, procedural_room_env())
    frame.image_bgr, frame.linear_rgb, frame.truth.corners_px, frame.truth.irradiance_floor
"""

from probelit.synth.capture import (SynthFrame, SynthTruth, orbit_pose, probe_outline, project_points,
                                    random_pose, render_frame, rig_in_view)
from probelit.synth.envs import (Lamp, add_lamps, auto_exposure, floor_irradiance, irradiance, lamp_share,
                                 procedural_room_env)
from probelit.synth.scene import DEFAULT_CAMERA_FILE, DEFAULT_RIG_FILE, default_camera, default_rig
from probelit.synth.sequences import light_switch_sequence, orbit_sequence, static_sequence

__all__ = [
    "render_frame", "SynthFrame", "SynthTruth", "default_rig", "default_camera", "procedural_room_env",
    "add_lamps", "random_pose", "Lamp", "auto_exposure", "floor_irradiance", "irradiance", "lamp_share",
    "orbit_pose", "rig_in_view", "probe_outline", "project_points", "static_sequence", "orbit_sequence",
    "light_switch_sequence", "DEFAULT_CAMERA_FILE", "DEFAULT_RIG_FILE",
]
