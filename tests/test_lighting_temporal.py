"""LightingFilter: still scenes do not flicker, real changes show at once.

Map-domain tests here (noisy maps of known lighting); the end-to-end ones on synthetic
captures (pose noise, a lamp switched on) are in test_lighting_synth.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from probelit.core.color import luminance
from probelit.core.envmap import equirect_directions
from probelit.core.sh import sh_irradiance
from probelit.lighting.estimate import lighting_from_env
from probelit.lighting.temporal import LightingFilter, irradiance_change
from probelit.synth import Lamp, add_lamps

W, H = 256, 128
UP = np.array([0.0, 0.0, 1.0], np.float32)


def _room() -> np.ndarray:
    z = equirect_directions(W, H)[..., 2:3]
    sky = np.repeat(0.25 + 0.15 * z, 3, axis=2).astype(np.float32)
    return add_lamps(sky, [Lamp([0.3, 0.2, 0.9], [2.0, 1.9, 1.7], 0.05)])


def _noisy(env: np.ndarray, rng, rel: float = 0.04) -> np.ndarray:
    """Per-frame global gain jitter (auto-exposure, pose) and pixel noise."""
    gain = 1.0 + rel * rng.standard_normal()
    return (env * gain * (1.0 + 0.05 * rng.standard_normal(env.shape[:2])[..., None])).astype(np.float32)


def _e_up(lighting) -> float:
    return float(luminance(sh_irradiance(lighting.sh, UP)))


def test_still_scene_does_not_flicker():
    rng = np.random.default_rng(1)
    env = _room()
    f = LightingFilter()
    raw_changes, out_changes, prev_raw, prev_out = [], [], None, None
    for i in range(30):
        raw = lighting_from_env(_noisy(env, rng))
        out = f.update(raw, confidence=1.0)
        if i >= 10:  # after the filter has settled
            raw_changes.append(abs(_e_up(raw) / prev_raw - 1))
            out_changes.append(abs(_e_up(out) / prev_out - 1))
        prev_raw, prev_out = _e_up(raw), _e_up(out)
        assert not out.meta["filter"]["snapped"] or i == 0
        lamp = np.array([0.3, 0.2, 0.9]) / np.linalg.norm([0.3, 0.2, 0.9])
        assert out.lights and np.dot(out.lights[0].direction, lamp) > 0.999
    print(f"\nframe-to-frame change of E(+Z): raw mean {100 * np.mean(raw_changes):.2f} %, "
          f"filtered mean {100 * np.mean(out_changes):.2f} %, max {100 * np.max(out_changes):.2f} %")
    assert np.max(out_changes) < 0.01
    assert np.mean(out_changes) < 0.35 * np.mean(raw_changes)


def test_lamp_switched_on_shows_within_three_frames():
    rng = np.random.default_rng(2)
    base = _room()
    lit = add_lamps(base, [Lamp([-0.5, 0.4, 0.77], [6.0, 6.0, 5.5], 0.05)])
    f = LightingFilter()
    for _ in range(12):
        out = f.update(lighting_from_env(_noisy(base, rng, 0.02)), confidence=0.9)
    e_old = _e_up(out)
    e_new = _e_up(lighting_from_env(lit))
    reached = []
    for _ in range(4):
        out = f.update(lighting_from_env(_noisy(lit, rng, 0.02)), confidence=0.9)
        reached.append((_e_up(out) - e_old) / (e_new - e_old))
    print(f"\nfraction of the new irradiance after 1..4 frames: {np.round(reached, 3)}")
    assert reached[2] >= 0.9
    assert any(abs(L.direction @ (np.array([-0.5, 0.4, 0.77]) / np.linalg.norm([-0.5, 0.4, 0.77]))) > 0.999
               for L in out.lights)


def test_one_bad_frame_does_not_snap():
    rng = np.random.default_rng(3)
    env = _room()
    f = LightingFilter()
    for _ in range(10):
        out = f.update(lighting_from_env(_noisy(env, rng, 0.02)))
    before = _e_up(out)
    out = f.update(lighting_from_env(env * 3.0))  # a single glitch (exposure jump)
    assert not out.meta["filter"]["snapped"]
    assert abs(_e_up(out) / before - 1) < 0.01
    out = f.update(lighting_from_env(_noisy(env, rng, 0.02)))
    assert abs(_e_up(out) / before - 1) < 0.03


def test_low_confidence_frames_weigh_less():
    env = _room()
    a, b = LightingFilter(), LightingFilter()
    a.update(lighting_from_env(env), confidence=1.0)
    b.update(lighting_from_env(env), confidence=1.0)
    brighter = lighting_from_env(env * 1.08)  # below the change threshold
    ea = _e_up(a.update(brighter, confidence=1.0))
    eb = _e_up(b.update(brighter, confidence=0.2, pose_stable=False))
    e0 = _e_up(lighting_from_env(env))
    assert e0 < eb < ea
    assert irradiance_change(brighter.sh, lighting_from_env(env).sh) < 0.1
    # Confidence 0: nothing changes.
    c = LightingFilter()
    c.update(lighting_from_env(env), confidence=1.0)
    assert _e_up(c.update(brighter, confidence=0.0)) == e0


def _exposure_video(exposures, rng):
    """The room's still lighting seen at each exposure in turn (with the frames' noise)."""
    env = _room()
    return [(k, lighting_from_env(_noisy(env, rng, 0.01) * np.float32(k))) for k in exposures], _e_up(
        lighting_from_env(env))


def test_an_exposure_change_told_by_its_step_is_divided_out():
    """Every fourth frame at 1/16 of the exposure (darker frames for the probe, or an auto
    exposure swinging): told each frame's step, the filter's output is the room's lighting
    at that frame's exposure on every frame, and nothing reads as a change of light. Not told,
    a dark frame reads as the light going out: held back, its object drawn 16 x too bright."""
    exposures = [1 / 16 if i % 4 == 2 else 1.0 for i in range(16)]
    frames, e_true = _exposure_video(exposures, np.random.default_rng(4))
    told, blind = LightingFilter(), LightingFilter()
    last = None
    for i, (k, raw) in enumerate(frames):
        out = told.update(raw, exposure_step=None if last is None else k / last)
        last = k
        assert abs(_e_up(out) / (k * e_true) - 1) < 0.03, i
        assert out.meta["filter"]["exposure"] == pytest.approx(k) and (i == 0 or not out.meta["filter"]["snapped"])
        held = blind.update(raw)
        if i >= 2 and k < 1:
            assert _e_up(held) / (k * e_true) > 10  # the old behaviour, for contrast
    assert told.exposure == pytest.approx(1.0)


def test_an_auto_exposure_ramp_is_followed_at_once_and_noise_in_the_steps_is_not():
    """An auto exposure closing down to half over ten frames: the output follows it to within
    the dead band (2 %), where without the steps it lags behind. At a fixed exposure the
    measured steps' noise (the paper's, a few tenths of a per cent) stays inside the dead band:
    the output is the same as without them."""
    rng = np.random.default_rng(5)
    exposures = [1.0] * 5 + [1.0 - 0.05 * i for i in range(1, 11)] + [0.5] * 5
    frames, e_true = _exposure_video(exposures, rng)
    told, blind = LightingFilter(), LightingFilter()
    lag_told, lag_blind, last = [], [], None
    for k, raw in frames:
        lag_told.append(abs(_e_up(told.update(raw, exposure_step=None if last is None else k / last)) / (k * e_true) - 1))
        lag_blind.append(abs(_e_up(blind.update(raw)) / (k * e_true) - 1))
        last = k
    print(f"\nexposure ramp 1 -> 0.5: output off by at most {100 * max(lag_told):.1f} % told the steps, "
          f"{100 * max(lag_blind):.1f} % not")
    assert max(lag_told) < 0.035 and max(lag_blind) > 0.1
    steady, noisy = LightingFilter(), LightingFilter()
    paper = 1.0 + 0.003 * rng.standard_normal(12)  # each frame's paper: its step is the ratio of two
    for i, (_, raw) in enumerate(_exposure_video([1.0] * 12, rng)[0]):
        a = steady.update(raw)
        b = noisy.update(raw, exposure_step=None if i == 0 else paper[i] / paper[i - 1])
        np.testing.assert_array_equal(a.sh, b.sh)
    assert noisy.exposure == 1.0
