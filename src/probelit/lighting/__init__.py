"""The lighting stage: from the probe's environment map to SH, main lights and an ambient SH.

    from probelit.lighting import estimate_lighting, lighting_from_env, LightingFilter
    lighting = estimate_lighting(frame_bgr, camera, rig, pose)      # one frame, pose known
    lighting = lighting_from_env(read_env("room.hdr"))              # a map of your own
    filtered = LightingFilter().update(lighting)                     # every frame of a video
"""

from probelit.lighting.estimate import estimate_lighting, lighting_from_env, observation_confidence
from probelit.lighting.json_io import read_lighting_json, write_lighting_json
from probelit.lighting.lights import find_lights, median_cut, median_cut_lights, seed_brightest_light
from probelit.lighting.sh import irradiance_sh, light_sh, sh_ambient_from_lights
from probelit.lighting.temporal import LightingFilter, irradiance_change
from probelit.lighting.types import Light, Lighting

__all__ = [
    "Light", "Lighting", "LightingFilter", "estimate_lighting", "find_lights", "irradiance_change",
    "irradiance_sh", "light_sh", "lighting_from_env", "median_cut", "median_cut_lights",
    "observation_confidence", "read_lighting_json", "seed_brightest_light", "sh_ambient_from_lights",
    "write_lighting_json",
]
