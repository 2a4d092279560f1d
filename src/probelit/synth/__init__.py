"""Synthetic captures of the rig with exact ground truth, ray-cast in NumPy (no OpenGL).

    from probelit.synth import render_frame, default_rig, default_camera, procedural_room_env
    env = procedural_room_env()                      # an indoor room whose lamps clip
    frame = render_frame(default_camera(), default_rig(), random_pose(rng), env,
                         exposure=auto_exposure(env))
    frame.image_bgr                                  # what a webcam delivers (uint8 BGR)
    frame.linear_rgb                                 # exposure x radiance, before noise and clipping
    frame.truth.corners_px, frame.truth.pose, frame.truth.irradiance_floor, frame.truth.env ...

Scene in the marker frame M (CONVENTIONS.md): wooden floor z = 0, A4 paper holding the marker
and the ball's footprint, the marker printed on it (ArUco / AprilTag dictionaries, ARToolKit
templates), the mirror ball floating at the rig's probe centre. Lambertian surfaces get
albedo x E / pi with E the map's exact +Z irradiance; the ball mirrors the map (distant
environment). Optional: the ball's shadow (``ball_shadow=True``), lens distortion, blur, noise
(linear units), JPEG. Sequences for video tests are generators (sequences.py).
"""

from probelit.synth.capture import (SynthFrame, SynthTruth, orbit_pose, pixel_rays, probe_outline, project_points,
                                    random_pose, render_frame, rig_in_view)
from probelit.synth.envs import (Lamp, add_lamps, auto_exposure, floor_irradiance, irradiance, lamp_share,
                                 lamp_weights, procedural_room_env)
from probelit.synth.scene import DEFAULT_CAMERA_FILE, DEFAULT_RIG_FILE, INK_ALBEDO, default_camera, default_rig
from probelit.synth.sequences import (clipped_lamp_views, light_switch_sequence, orbit_poses, orbit_sequence,
                                      static_sequence)
from probelit.synth.shadow import ball_shadow_irradiance

__all__ = [
    "render_frame", "SynthFrame", "SynthTruth", "default_rig", "default_camera", "procedural_room_env",
    "add_lamps", "random_pose", "Lamp", "auto_exposure", "floor_irradiance", "irradiance", "lamp_share",
    "lamp_weights", "orbit_pose", "orbit_poses", "rig_in_view", "probe_outline", "project_points", "pixel_rays",
    "static_sequence", "orbit_sequence", "light_switch_sequence", "clipped_lamp_views", "ball_shadow_irradiance",
    "DEFAULT_CAMERA_FILE", "DEFAULT_RIG_FILE", "INK_ALBEDO",
]
