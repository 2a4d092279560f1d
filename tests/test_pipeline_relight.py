"""When the per-frame pipeline re-lights the renderer and recasts the floor shadow."""

from __future__ import annotations

import numpy as np

from probelit.apps.pipeline import lighting_changed
from probelit.lighting.types import Light, Lighting


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def lighting(lights) -> Lighting:
    sh = np.zeros((9, 3))
    sh[0] = 0.5
    return Lighting(sh=sh, lights=lights)


LAMP = unit([0.3, 0.2, 0.9])
WINDOW = unit([-0.8, 0.1, 0.5])


def lamp_split(share: float, lamp=LAMP, scale: float = 1.0) -> Lighting:
    """One lamp that median cut split into two lights 4 degrees apart (shares ``share``,
    1 - ``share``), and a window light."""
    side = unit(lamp + np.radians(4.0) * unit(np.cross(lamp, [0, 0, 1])))
    return lighting([Light(lamp, [scale * share] * 3, 0.01), Light(side, [scale * (1 - share)] * 3, 0.01),
                     Light(WINDOW, [0.4] * 3, 0.05)])


def test_a_lamp_split_differently_is_not_a_change():
    assert not lighting_changed(lamp_split(0.6), lamp_split(0.45))
    assert not lighting_changed(lamp_split(0.6), lamp_split(0.6))


def test_a_brighter_moved_or_new_light_is_a_change():
    assert lighting_changed(lamp_split(0.6), lamp_split(0.6, scale=1.3))
    moved = unit(LAMP + np.radians(6.0) * unit(np.cross(LAMP, [0, 0, 1])))
    assert lighting_changed(lamp_split(0.6), lamp_split(0.6, lamp=moved))
    more = lamp_split(0.6)
    more.lights.append(Light(unit([0.0, -0.9, 0.4]), [0.5] * 3, 0.02))
    assert lighting_changed(more, lamp_split(0.6)) and lighting_changed(lamp_split(0.6), more)
    assert lighting_changed(lamp_split(0.6), None)
