"""The lighting JSON of ``--json`` (CONVENTIONS.md, "Lighting JSON"): write and read.

Keys: marker_found, pose {R, t}, probe {center_px, radius_px, visible_fraction}, sh (nine RGB
triples of radiance SH), lights [{direction, color, solid_angle}], env. Extra keys written here:
sh_ambient, lights[].extent_rad, confidence, lighting_meta. Readers must accept extra keys;
writers never leave a contract key out (null where there is nothing, e.g. no marker).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from probelit.core.errors import ProbelitError
from probelit.core.types import Pose
from probelit.lighting.types import Light, Lighting
from probelit.probe.environment import ProbeObservation

__all__ = ["write_lighting_json", "read_lighting_json", "lighting_to_dict"]


def _floats(a) -> list:
    return np.asarray(a, np.float64).round(9).tolist()


def _jsonable(v):
    """Plain JSON values for a meta entry, or None when it is not worth writing."""
    if isinstance(v, (bool, int, float, str)) or v is None:
        return v
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray) and v.size <= 64:
        return _floats(v)
    if isinstance(v, (list, tuple)) and len(v) <= 64:
        try:
            return json.loads(json.dumps(v, default=float))
        except (TypeError, ValueError):
            return None
    if isinstance(v, dict):
        out = {str(k): _jsonable(x) for k, x in v.items()}
        return {k: x for k, x in out.items() if x is not None}
    return None


def lighting_to_dict(lighting: Lighting | None, pose: Pose | None,
                     observation: ProbeObservation | None, marker_found: bool,
                     env_path: str | os.PathLike | None) -> dict:
    """The JSON object for one frame (every contract key present)."""
    d = {
        "marker_found": bool(marker_found),
        "pose": None if pose is None else {"R": _floats(pose.R), "t": _floats(pose.t)},
        "probe": None if observation is None else {
            "center_px": _floats(observation.center_px),
            "radius_px": float(observation.radius_px),
            "visible_fraction": float(observation.visible_fraction),
        },
        "sh": None if lighting is None else _floats(lighting.sh),
        "lights": [] if lighting is None else [
            {"direction": _floats(L.direction), "color": _floats(L.color),
             "solid_angle": float(L.solid_angle), "extent_rad": float(L.extent_rad)}
            for L in lighting.lights],
        "env": None if env_path is None else os.fspath(env_path),
    }
    if lighting is not None:
        if lighting.sh_ambient is not None:
            d["sh_ambient"] = _floats(lighting.sh_ambient)
        d["confidence"] = float(lighting.confidence)
        meta = _jsonable(lighting.meta)
        if meta:
            d["lighting_meta"] = meta
    return d


def write_lighting_json(path: str | os.PathLike, lighting: Lighting | None, pose: Pose | None,
                        observation: ProbeObservation | None, marker_found: bool,
                        env_path: str | os.PathLike | None) -> None:
    """Write the lighting JSON. With ``marker_found`` False, pass None for what is unknown."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(_dumps(lighting_to_dict(lighting, pose, observation, marker_found, env_path)))
    except OSError as err:
        raise ProbelitError(f"{p}: could not write ({err.strerror})") from None


def _dumps(d: dict) -> str:
    """Indented JSON with each innermost list of numbers on one line (R, t, RGB triples)."""
    text = json.dumps(d, indent=2)
    return re.sub(r"\[[^\[\]{}\"]*\]", lambda m: "[" + ", ".join(x.strip() for x in m.group(0)[1:-1].split(",")) + "]"
                  if m.group(0)[1:-1].strip() else "[]", text) + "\n"


_REQUIRED = ("marker_found", "pose", "probe", "sh", "lights", "env")


def _vec(v, shape, what: str, path) -> np.ndarray:
    try:
        a = np.asarray(v, np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != shape or not np.all(np.isfinite(a)):
        raise ProbelitError(f"{path}: {what} must be numbers of shape {shape}")
    return a


def read_lighting_json(path: str | os.PathLike, *, load_env: bool = False) -> tuple[Lighting | None, dict]:
    """Read a lighting JSON: (Lighting or None when it holds no lighting, the whole JSON dict).

    ``load_env``: also read the map named by ``env`` (relative to the JSON's folder) into
    ``Lighting.env``. Raises ProbelitError for a missing file, bad JSON or a missing key.
    """
    from probelit.probe.environment import Environment

    p = Path(path)
    if not p.is_file():
        raise ProbelitError(f"{p}: no such file")
    try:
        d = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ProbelitError(f"{p}: not a lighting JSON ({err})") from None
    if not isinstance(d, dict):
        raise ProbelitError(f"{p}: not a lighting JSON (top level is not an object)")
    missing = [k for k in _REQUIRED if k not in d]
    if missing:
        raise ProbelitError(f"{p}: lighting JSON lacks {', '.join(missing)}")
    if d["sh"] is None:
        return None, d
    sh = _vec(d["sh"], (9, 3), "sh", p).astype(np.float32)
    lights = []
    for i, L in enumerate(d["lights"] or []):
        if not isinstance(L, dict) or not all(k in L for k in ("direction", "color", "solid_angle")):
            raise ProbelitError(f"{p}: lights[{i}] needs direction, color and solid_angle")
        direction = _vec(L["direction"], (3,), f"lights[{i}].direction", p)
        n = np.linalg.norm(direction)
        if n == 0:
            raise ProbelitError(f"{p}: lights[{i}].direction is zero")
        lights.append(Light(direction / n, _vec(L["color"], (3,), f"lights[{i}].color", p),
                            float(L["solid_angle"]), float(L.get("extent_rad", 0.0))))
    amb = d.get("sh_ambient")
    amb = None if amb is None else _vec(amb, (9, 3), "sh_ambient", p).astype(np.float32)
    env = None
    if load_env and d.get("env"):
        from probelit.core.envmap import read_env

        ep = Path(d["env"])
        ep = ep if ep.is_absolute() else p.parent / ep
        eq = read_env(ep)
        env = Environment(eq, np.ones(eq.shape[:2], np.float32), np.zeros(eq.shape[:2], bool))
    lighting = Lighting(sh, lights, amb, env, float(d.get("confidence", 1.0)),
                        dict(d.get("lighting_meta") or {}))
    return lighting, d
