"""What the lighting stage hands to the renderer."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from probelit.probe.environment import Environment


@dataclass
class Light:
    """A main light, carried separately from the SH so that small bright lamps stay sharp."""

    direction: np.ndarray  # (3,) unit vector in M, from the probe towards the light
    color: np.ndarray  # (3,) radiance integrated over its solid angle = irradiance on a facing surface
    solid_angle: float  # steradians
    extent_rad: float = 0.0  # angular radius of the region it stands for

    def __post_init__(self) -> None:
        self.direction = np.asarray(self.direction, np.float64).reshape(3)
        self.color = np.asarray(self.color, np.float64).reshape(3)

    def scaled(self, k: float) -> Light:
        """A copy with the colour times ``k``."""
        return Light(self.direction.copy(), self.color * k, self.solid_angle, self.extent_rad)


@dataclass
class Lighting:
    """The room's lighting at the object."""

    sh: np.ndarray  # (9, 3) SH of radiance of the whole environment (CONVENTIONS basis)
    lights: list[Light]  # strongest first
    sh_ambient: np.ndarray | None = None  # (9, 3) SH of the environment with the lights taken out
    env: Environment | None = None
    confidence: float = 1.0
    meta: dict = field(default_factory=dict)

    def scaled(self, k: float, *, env: bool = True) -> Lighting:
        """The same lighting at ``k`` times the exposure: the SH, the ambient SH, the lights'
        colours and (``env``) the environment map times ``k`` (the rest shared, not copied)."""
        k = float(k)
        if k == 1.0:
            return self
        scale_env, env = env, self.env
        if scale_env and env is not None and env.equirect is not None:
            env = replace(env, equirect=(np.asarray(env.equirect, np.float32) * np.float32(k)))
        return replace(self, sh=(np.asarray(self.sh, np.float64) * k).astype(np.float32),
                       sh_ambient=None if self.sh_ambient is None
                       else (np.asarray(self.sh_ambient, np.float64) * k).astype(np.float32),
                       lights=[L.scaled(k) for L in self.lights],
                       env=env)
