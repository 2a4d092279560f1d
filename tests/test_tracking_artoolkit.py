"""ARToolKit template markers: pattern files, a real webcam frame, synthetic warps with known corners."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import shared_path
from probelit.core.color import linear_to_srgb, srgb_to_linear
from probelit.core.errors import ProbelitError
from probelit.core.types import MarkerSpec
from probelit.io.camera_file import load_camera
from probelit.tracking.artoolkit import detect_artoolkit_marker, read_pattern
from probelit.tracking.detect import detect_marker


def test_read_pattern_layout():
    patt = read_pattern(shared_path("markers", "artoolkit", "patt.hiro"))
    assert patt.rotations.shape == (4, 16, 16, 3)
    for h in range(4):  # rotation h is rotation 0 turned h x 90 degrees counter-clockwise
        np.testing.assert_array_equal(patt.rotations[h], np.rot90(patt.rotations[0], h, axes=(0, 1)))
    # Hiro as printed: the word is in the lower part, the upper part is plain white.
    assert patt.rotations[0][:6].mean() > 200 and patt.rotations[0][10:].mean() < 200


@pytest.mark.parametrize("text", ["1 2 3", "x " * 3072, " ".join(["300"] * 3072)])
def test_bad_pattern_file(tmp_path, text):
    path = tmp_path / "bad.patt"
    path.write_text(text)
    with pytest.raises(ProbelitError, match="bad.patt"):
        read_pattern(path)


def test_hiro_in_real_frame():
    frame = cv2.imread(str(shared_path("markers", "artoolkit", "320x240ABGR.png")))
    camera = load_camera(shared_path("markers", "artoolkit", "camera_para.dat"))
    spec = MarkerSpec("artoolkit", None, None, 0.08, shared_path("markers", "artoolkit", "patt.hiro"))
    det = detect_marker(frame, camera, spec)
    assert det is not None and det.confidence > 0.65
    # Corner order: the printed top-left corner is the one at the top of this frame (the word
    # "Hiro" runs down the lower-left side), then clockwise.
    np.testing.assert_allclose(det.corners_px, [[177, 21], [266.5, 134.5], [153.5, 218], [57.5, 92]], atol=2.0)
    pose = det.pose
    assert 0.12 < pose.t[2] < 0.3  # an 8 cm marker filling most of a 320x240 frame
    assert np.all(pose.to_camera(np.array([[0.04, 0.04, 0.0], [-0.04, -0.04, 0.0]]))[:, 2] > 0)
    normal_c = pose.R[:, 2]  # marker +Z in C: must face the camera
    assert normal_c @ pose.t < 0
    # The paper is folded through the marker, so four corners do not fit a flat square exactly;
    # 4 px RMS on a 150 px marker. The other candidate is far worse.
    assert det.reproj_err_px < 5.0
    assert det.candidates[1].reproj_err_px > 2 * det.reproj_err_px
    # The other classic template does not match this marker.
    kanji = read_pattern(shared_path("markers", "artoolkit", "patt.kanji"))
    assert detect_artoolkit_marker(frame, kanji) is None


def _render_marker(marker_bgr: np.ndarray, corners: np.ndarray, size=(640, 480), blur=1.0, seed=0):
    """The marker image warped onto a bright page with its square's corners at ``corners``,
    blurred in linear light (as optics do), sRGB-encoded, with a little noise."""
    s = marker_bgr.shape[1]
    src = np.float32([[-0.5, -0.5], [s - 0.5, -0.5], [s - 0.5, s - 0.5], [-0.5, s - 0.5]])
    H = cv2.getPerspectiveTransform(src, corners.astype(np.float32))
    lin = srgb_to_linear(marker_bgr / 255.0)
    warped = cv2.warpPerspective(lin, H, size, flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.ones(marker_bgr.shape[:2], np.float32), H, size, flags=cv2.INTER_AREA)
    page = np.full((size[1], size[0], 3), 0.8, np.float32)
    img = page * (1 - mask[..., None]) + warped
    img = cv2.GaussianBlur(img, (0, 0), blur)
    rng = np.random.default_rng(seed)
    code = linear_to_srgb(img) * 255 + rng.normal(0, 1.0, img.shape)
    return np.clip(code + 0.5, 0, 255).astype(np.uint8)


def test_synthetic_warps_corners_and_orientation():
    marker = cv2.imread(str(shared_path("markers", "artoolkit", "hiro.png")), cv2.IMREAD_COLOR)
    marker = marker[:, : marker.shape[0]]  # the black square (276 x 276)
    patt = read_pattern(shared_path("markers", "artoolkit", "patt.hiro"))
    rng = np.random.default_rng(1)
    base = np.array([[220, 110], [430, 150], [410, 360], [190, 330]], np.float64)
    for trial in range(8):
        corners = base + rng.uniform(-30, 30, (4, 2))
        corners = np.roll(corners, trial % 4, axis=0)  # the marker turned by trial x 90 degrees
        frame = _render_marker(marker, corners, seed=trial)
        found = detect_artoolkit_marker(frame, patt)
        assert found is not None
        got, conf = found
        assert conf > 0.8
        # The printed top-left comes first whatever the marker's rotation in the frame.
        err = np.linalg.norm(got - corners, axis=1)
        assert err.max() < 0.3, (trial, err)
