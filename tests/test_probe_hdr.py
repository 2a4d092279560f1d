"""Merging exposure brackets to linear HDR in the reference exposure's camera units."""

from __future__ import annotations

import numpy as np
import pytest

from probelit.core.color import decode_8bit, encode_8bit
from probelit.core.errors import ProbelitError
from probelit.probe.hdr import HAT, calibrate_response, estimate_exposure_ratios, merge_brackets

EXPOSURES = [1.0, 0.25, 1 / 16, 4.0]


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(0)
    L = np.exp(rng.uniform(np.log(0.002), np.log(12.0), (96, 96, 3))).astype(np.float32)
    return L, [encode_8bit(np.clip(L * e, 0, 1)) for e in EXPOSURES]


def test_hat_weight_is_zero_at_the_ends():
    assert HAT[0] == 0 and HAT[255] == 0 and HAT[127] > 0.99 and HAT[128] > 0.99


def test_srgb_merge_recovers_radiance(scene):
    L, frames = scene
    H = merge_brackets(frames, EXPOSURES)
    rel = np.abs(H - L) / L
    assert np.median(rel) < 0.01
    seen = L * min(EXPOSURES) < 0.99  # not clipped in the shortest exposure
    assert np.percentile(rel[seen], 99) < 0.05
    # Camera units of the reference: where it is well exposed, it equals its own decode.
    ref = decode_8bit(frames[0])
    mid = (frames[0][..., ::-1] > 30) & (frames[0][..., ::-1] < 220)
    assert np.allclose(H[mid], ref[mid], rtol=0.03)
    assert H.max() > 5.0  # far above the clip level of one frame


def test_exposure_ratios_are_estimated(scene):
    _, frames = scene
    assert np.allclose(estimate_exposure_ratios(frames), EXPOSURES, rtol=0.02)
    L, _ = scene
    H = merge_brackets(frames)
    assert np.median(np.abs(H - L) / L) < 0.015


def test_debevec_response_merge(scene):
    L, frames = scene
    resp = calibrate_response(frames, EXPOSURES)
    assert resp.shape == (256, 3) and np.allclose(resp[255], 1.0) and np.all(np.diff(resp, axis=0) >= 0)
    H = merge_brackets(frames, EXPOSURES, response="debevec")
    # The Debevec curve is defined up to a scale per channel: compare after a global fit.
    sel = (L > 0.01) & (L < 5)
    k = np.median(L[sel] / H[sel])
    assert np.median(np.abs(H * k - L)[sel] / L[sel]) < 0.05


def test_bad_brackets_are_user_errors(scene):
    _, frames = scene
    with pytest.raises(ProbelitError, match="size"):
        merge_brackets([frames[0], frames[1][:50]], [1, 2])
    with pytest.raises(ProbelitError, match="exposures"):
        merge_brackets(frames[:2], [1.0])
    with pytest.raises(ProbelitError):
        merge_brackets([], None)
