"""Rig files (CONVENTIONS.md, "Rig file"): the marker, the mirror ball and the paper, in YAML.

Every field is checked; a bad one raises a one-line ProbelitError naming the file and the field.
"""

from __future__ import annotations

import os
from numbers import Real
from pathlib import Path

import cv2
import numpy as np
import yaml

from probelit.core.errors import ProbelitError
from probelit.core.types import MarkerSpec, ProbeSpec, Rig

FAMILIES = ("aruco", "apriltag", "artoolkit")
DEFAULT_PAPER_ALBEDO = 0.85


def predefined_dictionaries() -> dict[str, int]:
    """cv2.aruco's predefined dictionary names -> their codes (both spellings of AprilTag's)."""
    names = {}
    for name in dir(cv2.aruco):
        if name.startswith("DICT_") and isinstance(getattr(cv2.aruco, name), int):
            names[name] = getattr(cv2.aruco, name)
    return names


def _fail(path: Path, field: str, what: str) -> ProbelitError:
    return ProbelitError(f"rig file {path}: {field}: {what}")


def _number(path: Path, field: str, value, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(float(value)):
        raise _fail(path, field, f"expected a number, got {value!r}")
    if positive and float(value) <= 0:
        raise _fail(path, field, f"must be positive, got {value!r}")
    return float(value)


def _vector3(path: Path, field: str, value) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise _fail(path, field, f"expected 3 numbers [x, y, z], got {value!r}")
    return np.array([_number(path, field, v, positive=False) for v in value])


def _unit_interval(path: Path, field: str, value) -> np.ndarray:
    """A scalar or [r, g, b] in (0, 1]."""
    vals = value if isinstance(value, (list, tuple)) else [value]
    if len(vals) not in (1, 3):
        raise _fail(path, field, f"expected a number or [r, g, b], got {value!r}")
    out = np.array([_number(path, field, v, positive=False) for v in vals])
    if np.any(out <= 0) or np.any(out > 1):
        raise _fail(path, field, f"values must be in (0, 1], got {value!r}")
    return np.broadcast_to(out, (3,)).copy()


def _mapping(path: Path, field: str, value) -> dict:
    if not isinstance(value, dict):
        raise _fail(path, field, f"expected a mapping, got {type(value).__name__}")
    return value


def parse_rig(data: dict, path: Path) -> Rig:
    """Validate the parsed YAML of a rig file at ``path`` (used to resolve the pattern file)."""
    data = _mapping(path, "top level", data)
    marker = _mapping(path, "marker", data.get("marker"))
    probe = _mapping(path, "probe", data.get("probe"))

    family = marker.get("family")
    if family not in FAMILIES:
        raise _fail(path, "marker.family", f"must be one of {', '.join(FAMILIES)}, got {family!r}")
    size = _number(path, "marker.size", marker.get("size"))
    dictionary = marker.get("dictionary")
    marker_id = marker.get("id")
    pattern = None
    if family in ("aruco", "apriltag"):
        known = predefined_dictionaries()
        if not isinstance(dictionary, str) or dictionary not in known:
            raise _fail(path, "marker.dictionary", f"{dictionary!r} is not a cv2.aruco predefined "
                        "dictionary (e.g. DICT_4X4_50, DICT_APRILTAG_36h11)")
        is_april = dictionary.upper().startswith("DICT_APRILTAG_")
        if family == "apriltag" and not is_april:
            raise _fail(path, "marker.dictionary", f"family apriltag needs a DICT_APRILTAG_* dictionary, "
                        f"got {dictionary!r}")
        if family == "aruco" and is_april:
            raise _fail(path, "marker.dictionary", f"{dictionary!r} is an AprilTag dictionary: "
                        "use family apriltag")
        if marker_id is None:
            raise _fail(path, "marker.id", f"missing (family {family} needs the marker's id)")
        if isinstance(marker_id, bool) or not isinstance(marker_id, int) or marker_id < 0:
            raise _fail(path, "marker.id", f"expected a non-negative integer, got {marker_id!r}")
        n_ids = cv2.aruco.getPredefinedDictionary(known[dictionary]).bytesList.shape[0]
        if marker_id >= n_ids:
            raise _fail(path, "marker.id", f"{marker_id} is not in {dictionary} (ids 0..{n_ids - 1})")
    else:
        patt = marker.get("pattern")
        if not isinstance(patt, str) or not patt:
            raise _fail(path, "marker.pattern", "missing (family artoolkit needs a template file)")
        pattern = (path.parent / patt).resolve() if not os.path.isabs(patt) else Path(patt)
        if not pattern.is_file():
            raise _fail(path, "marker.pattern", f"file not found: {pattern}")
        from probelit.tracking.artoolkit import read_pattern

        try:
            read_pattern(pattern)
        except ProbelitError as err:
            raise _fail(path, "marker.pattern", str(err)) from None
        dictionary = None
        if marker_id is not None and (isinstance(marker_id, bool) or not isinstance(marker_id, int)):
            raise _fail(path, "marker.id", f"expected an integer, got {marker_id!r}")

    center = _vector3(path, "probe.center", probe.get("center"))
    radius = _number(path, "probe.radius", probe.get("radius"))
    reflectance = _unit_interval(path, "probe.reflectance", probe.get("reflectance", 1.0))
    paper = data.get("paper", {}) or {}
    paper = _mapping(path, "paper", paper)
    albedo = float(_unit_interval(path, "paper.albedo", paper.get("albedo", DEFAULT_PAPER_ALBEDO))[0])
    if isinstance(paper.get("albedo"), (list, tuple)):
        raise _fail(path, "paper.albedo", "expected one number in (0, 1]")

    return Rig(MarkerSpec(family, dictionary, marker_id, size, pattern),
               ProbeSpec(center, radius, reflectance), albedo, path)


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig YAML file; ProbelitError naming the file and field if bad."""
    path = Path(path)
    if not path.is_file():
        raise ProbelitError(f"rig file {path}: not found")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        first = str(err).splitlines()[0] if str(err) else err.__class__.__name__
        raise ProbelitError(f"rig file {path}: not readable as YAML ({first})") from None
    return parse_rig(data, path.resolve())


def rig_to_dict(rig: Rig, relative_to: Path | None = None) -> dict:
    """The YAML mapping of ``rig``; the pattern path relative to ``relative_to`` when possible."""
    m, p = rig.marker, rig.probe
    marker: dict = {"family": m.family}
    if m.dictionary is not None:
        marker["dictionary"] = m.dictionary
    if m.id is not None:
        marker["id"] = int(m.id)
    marker["size"] = float(m.size_m)
    if m.pattern is not None:
        patt = Path(m.pattern)
        if relative_to is not None:
            try:
                patt = Path(os.path.relpath(patt.resolve(), relative_to.resolve()))
            except ValueError:  # another drive (Windows)
                pass
        marker["pattern"] = patt.as_posix()
    refl = np.asarray(p.reflectance, np.float64)
    probe = {"center": [float(v) for v in p.center_m], "radius": float(p.radius_m),
             "reflectance": float(refl[0]) if np.all(refl == refl[0]) else [float(v) for v in refl]}
    return {"marker": marker, "probe": probe, "paper": {"albedo": float(rig.paper_albedo)}}


def save_rig(path: str | Path, rig: Rig) -> None:
    """Write ``rig`` as a rig YAML file (pattern path relative to the file's folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(rig_to_dict(rig, path.parent), sort_keys=False))
