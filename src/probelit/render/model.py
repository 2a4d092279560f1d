"""Models: load any format trimesh reads and place it in the marker frame M.

Placement follows CONVENTIONS ("Models"): model units are metres; glTF (and, by default, OBJ,
PLY, STL) are +Y up and enter M as (x, y, z) -> (x, -z, y); ``up='z'`` keeps Z-up files as
they are; then ``scale``, a turn ``yaw_deg`` about +Z and ``offset_m`` (see
:func:`probelit.core.frames.model_to_marker`). The model's origin sits at the marker origin.

Materials are mapped onto glTF metallic-roughness, and the original system's ("seed")
parameters Kd, Ks, Ns, Kr are kept beside them:
- glTF: baseColorFactor/Texture, metallicFactor, roughnessFactor, metallicRoughnessTexture
  (G = roughness, B = metallic) as given; seed Kd = base (1 - metallic),
  Ks = mix(0.04, base, metallic), Ns = 2 / roughness^2 - 2, Kr = metallic (1 - roughness).
- OBJ/MTL: Kd -> base colour, map_Kd -> base colour texture, Ns -> roughness
  sqrt(2 / (Ns + 2)), Ks -> metallic hint (the part of the specular colour that exceeds the
  diffuse: (|Ks| - |Kd|) / |Ks|, 0 for ordinary plastics). An OBJ without MTL gets the default
  material (grey 0.8, roughness 0.5).
Normal maps and emission are not used.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from probelit.core.errors import ProbelitError
from probelit.core.frames import model_to_marker

MAX_TEXTURE_PX = 1024  # textures are downsized to this; llvmpipe samples them on the CPU


@dataclass
class Material:
    """Metallic-roughness material plus the seed model's Phong parameters.

    Colours are linear RGB(A) factors; textures are uint8 images with row 0 = top of the image:
    ``base_color_texture`` (H, W, 4) sRGB-encoded, ``metallic_roughness_texture`` (H, W, 3)
    linear (G = roughness, B = metallic, glTF).
    """

    name: str = "default"
    base_color: np.ndarray = field(default_factory=lambda: np.array([0.8, 0.8, 0.8, 1.0], np.float32))
    base_color_texture: np.ndarray | None = None
    metallic: float = 0.0
    roughness: float = 0.5
    metallic_roughness_texture: np.ndarray | None = None
    kd: np.ndarray = field(default_factory=lambda: np.array([0.8, 0.8, 0.8], np.float32))  # seed diffuse
    ks: np.ndarray = field(default_factory=lambda: np.array([0.04, 0.04, 0.04], np.float32))  # seed specular
    ns: float = 6.0  # seed Phong exponent
    kr: float = 0.0  # seed mirror reflection weight
    double_sided: bool = True
    specular: float = 1.0  # scales the dielectric F0 = 0.04 (0: purely diffuse, 1: glTF default)

    @staticmethod
    def metallic_roughness(base_color=(0.8, 0.8, 0.8, 1.0), metallic: float = 0.0, roughness: float = 0.5,
                           name: str = "material", **textures) -> "Material":
        """A material from glTF-style factors, with the seed parameters derived from them."""
        base = np.asarray(base_color, np.float32).ravel()
        if base.size == 3:
            base = np.r_[base, 1.0].astype(np.float32)
        m, r = float(np.clip(metallic, 0, 1)), float(np.clip(roughness, 0.02, 1))
        kd = base[:3] * (1 - m)
        ks = 0.04 * (1 - m) + base[:3] * m
        return Material(name=name, base_color=base, metallic=m, roughness=r,
                        kd=kd.astype(np.float32), ks=ks.astype(np.float32),
                        ns=float(2 / r**2 - 2), kr=float(m * (1 - r)), **textures)

    @staticmethod
    def phong(kd=(0.8, 0.8, 0.8), ks=(0.0, 0.0, 0.0), ns: float = 10.0, kr: float = 0.0,
              name: str = "material", base_color_texture: np.ndarray | None = None) -> "Material":
        """A material from OBJ/MTL-style Phong parameters, mapped onto metallic-roughness."""
        kd = np.asarray(kd, np.float32).ravel()[:3]
        ks = np.asarray(ks, np.float32).ravel()[:3]
        lkd, lks = float(kd.mean()), float(ks.mean())
        metallic = float(np.clip((lks - lkd) / lks, 0, 1)) if lks > 1e-6 else 0.0
        base = kd * (1 - metallic) + ks * metallic
        roughness = float(np.clip(np.sqrt(2 / (max(ns, 0.0) + 2)), 0.02, 1.0))
        return Material(name=name, base_color=np.r_[base, 1.0].astype(np.float32),
                        base_color_texture=base_color_texture, metallic=metallic, roughness=roughness,
                        kd=kd, ks=ks, ns=float(ns), kr=float(kr))


@dataclass
class MeshPart:
    """One drawable piece: a triangle list with one material, in M after placement."""

    positions_m: np.ndarray  # (N, 3) float32, metres in M
    normals: np.ndarray  # (N, 3) float32 unit, in M
    uvs: np.ndarray | None  # (N, 2) float32, OpenGL/OBJ convention (v = 0 at the image bottom)
    indices: np.ndarray  # (T, 3) uint32
    material: Material
    colors: np.ndarray | None = None  # (N, 4) float32 linear per-vertex colour multiplier
    ao: np.ndarray | None = None  # (N,) float32 baked ambient occlusion (1 = open), see render.ao
    _closed: bool | None = field(default=None, repr=False)

    @property
    def closed(self) -> bool:
        """Whether the part is a closed surface wound outwards (watertight once vertices split
        at UV or normal seams are merged by position, consistent winding, positive volume):
        then its back faces are never seen from outside and the renderer may cull them."""
        if self._closed is None:
            import trimesh

            m = trimesh.Trimesh(np.asarray(self.positions_m, np.float64), np.asarray(self.indices), process=False)
            m.merge_vertices(merge_tex=True, merge_norm=True)
            self._closed = bool(m.is_watertight and m.is_winding_consistent and m.volume > 0)
        return self._closed


@dataclass
class Model:
    parts: list[MeshPart]
    source: Path | None = None

    @property
    def bounds_m(self) -> np.ndarray:
        """(2, 3) min and max corner in M, metres."""
        p = np.concatenate([part.positions_m for part in self.parts])
        return np.stack([p.min(0), p.max(0)]).astype(np.float64)

    @property
    def n_triangles(self) -> int:
        return int(sum(len(part.indices) for part in self.parts))

    def triangles_m(self) -> np.ndarray:
        """(T, 3, 3) float32 triangle corners in M (for shadows, AO, tests)."""
        return np.concatenate([part.positions_m[part.indices] for part in self.parts]).astype(np.float32)

    @staticmethod
    def from_trimesh(mesh, material: Material | None = None, placement: np.ndarray | None = None) -> "Model":
        """A one-part model from a ``trimesh.Trimesh`` already in M (or moved by ``placement``)."""
        part = _part_from_trimesh(mesh, np.eye(4) if placement is None else placement, Path("mesh"))
        if material is not None:
            part.material = material
        return Model([part])


def placement_matrix(up: str | None = None, scale: float = 1.0, yaw_deg: float = 0.0,
                     offset_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) model-to-M matrix (CONVENTIONS "Models"; ``up`` None means 'y')."""
    try:
        return model_to_marker(up or "y", scale, yaw_deg, offset_m)
    except ValueError as err:
        raise ProbelitError(f"--up: {err}") from err


def load_model(path, *, up: str | None = None, scale: float = 1.0, yaw_deg: float = 0.0,
               offset_m=(0.0, 0.0, 0.0)) -> Model:
    """Read a model file (OBJ+MTL, glTF/GLB, PLY, STL, ...) and place it in M.

    Raises ProbelitError when the file is missing, unreadable or holds no triangles.
    """
    import trimesh

    p = Path(os.fspath(path))
    if not p.is_file():
        raise ProbelitError(f"{p}: no such model file")
    if not np.isfinite(scale) or scale <= 0:
        raise ProbelitError(f"--scale {scale}: must be a positive number")
    T = placement_matrix(up, scale, yaw_deg, offset_m)
    try:
        scene = trimesh.load(str(p), force="scene")
    except Exception as err:  # trimesh raises many types for malformed files
        raise ProbelitError(f"{p}: not a readable model ({type(err).__name__}: {err})") from err
    parts = []
    for node in scene.graph.nodes_geometry:
        node_T, geom_name = scene.graph[node]
        mesh = scene.geometry.get(geom_name)
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            continue
        parts.append(_part_from_trimesh(mesh, T @ np.asarray(node_T, np.float64), p))
    if not parts:
        raise ProbelitError(f"{p}: the model holds no triangles")
    return Model(parts, source=p)


def _part_from_trimesh(mesh, T: np.ndarray, path: Path) -> MeshPart:
    """Mesh geometry moved by T (4, 4) with its material."""
    v = np.asarray(mesh.vertices, np.float64)
    pos = v @ T[:3, :3].T + T[:3, 3]
    n = np.asarray(mesh.vertex_normals, np.float64) @ np.linalg.inv(T[:3, :3])  # inverse transpose
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    if np.linalg.det(T[:3, :3]) < 0:  # a mirroring placement flips the winding
        faces = np.asarray(mesh.faces)[:, ::-1]
    else:
        faces = np.asarray(mesh.faces)
    if not np.all(np.isfinite(pos)):
        raise ProbelitError(f"{path}: the model has non-finite vertex coordinates")
    visual = mesh.visual
    uvs = getattr(visual, "uv", None)
    uvs = None if uvs is None or len(uvs) != len(v) else np.asarray(uvs, np.float32)
    colors = None
    if getattr(visual, "kind", None) == "vertex":
        from probelit.core.color import srgb_to_linear

        c = np.asarray(visual.vertex_colors, np.float32) / 255.0
        if c.shape == (len(v), 4) and np.ptp(c[:, :3]) > 1e-3:
            colors = np.c_[srgb_to_linear(c[:, :3]), c[:, 3]].astype(np.float32)
    material = _material_from_trimesh(getattr(visual, "material", None), path, uvs is not None)
    return MeshPart(pos.astype(np.float32), n.astype(np.float32), uvs,
                    np.ascontiguousarray(faces, np.uint32), material, colors)


def _image_array(img, mode: str) -> np.ndarray | None:
    """A PIL image as uint8 (H, W, C), row 0 = top, downsized to MAX_TEXTURE_PX."""
    if img is None:
        return None
    img = img.convert(mode)
    if max(img.size) > MAX_TEXTURE_PX:
        s = MAX_TEXTURE_PX / max(img.size)
        from PIL import Image

        img = img.resize((max(1, round(img.size[0] * s)), max(1, round(img.size[1] * s))), Image.LANCZOS)
    return np.ascontiguousarray(np.asarray(img, np.uint8))


def _material_from_trimesh(mat, path: Path, has_uv: bool) -> Material:
    from trimesh.visual.material import PBRMaterial, SimpleMaterial

    if isinstance(mat, PBRMaterial):
        base = mat.baseColorFactor
        base = np.array([1.0, 1.0, 1.0, 1.0]) if base is None else np.asarray(base, np.float64)
        if base.max() > 1.0:  # trimesh may hand factors back as uint8
            base = base / 255.0
        metallic = 1.0 if mat.metallicFactor is None else float(mat.metallicFactor)
        roughness = 1.0 if mat.roughnessFactor is None else float(mat.roughnessFactor)
        return Material.metallic_roughness(
            base, metallic, roughness, name=str(mat.name or "gltf"),
            base_color_texture=_image_array(mat.baseColorTexture, "RGBA"),
            metallic_roughness_texture=_image_array(mat.metallicRoughnessTexture, "RGB"))
    if isinstance(mat, SimpleMaterial):
        kw = mat.kwargs or {}
        tex = mat.image if (mat.image is not None and min(mat.image.size) > 2) else None
        if not kw and tex is None:  # trimesh's stand-in when the OBJ has no MTL
            return Material.metallic_roughness((0.8, 0.8, 0.8, 1.0), 0.0, 0.5, name="default")
        kd = np.asarray(kw.get("kd", np.asarray(mat.diffuse, np.float64)[:3] / 255.0), np.float64)
        ks = np.asarray(kw.get("ks", np.asarray(mat.specular, np.float64)[:3] / 255.0), np.float64)
        ns = kw.get("ns", mat.glossiness)
        ns = float(ns[0] if isinstance(ns, (list, tuple)) else (ns if ns is not None else 10.0))
        kr = kw.get("kr")
        kr = float(np.mean(np.asarray(kr, np.float64))) if kr is not None else 0.0
        return Material.phong(kd, ks, ns, kr, name=str(mat.name or "mtl"),
                              base_color_texture=_image_array(tex, "RGBA"))
    return Material.metallic_roughness((0.8, 0.8, 0.8, 1.0), 0.0, 0.5, name="default")
