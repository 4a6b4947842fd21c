"""Tiny scenes with known answers, shared by tests and benchmarks."""

from __future__ import annotations

import numpy as np

from vpp.simulation.config import ScanConfig
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner

DOWN = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # scanner +z = part −z, +x = +x


def looking_down(height: float, x: float = 0.0, y: float = 0.0, exposure_us: float = 500.0) -> ScanConfig:
    """A config whose scanner sits at (x, y, height) in the part frame looking down −z."""
    t = np.eye(4)
    t[:3, :3] = DOWN
    t[:3, 3] = [x, y, height]
    return ScanConfig(t, exposure_us)


def grid_plane(size: float, step: float, z: float = 0.0, face_id: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A square plane [-size/2, size/2]² at height z, normal +z, made of step × step squares."""
    n = int(round(size / step))
    xs = np.linspace(-size / 2, size / 2, n + 1)
    xx, yy = np.meshgrid(xs, xs)
    v = np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)], axis=1)
    i = np.arange(n)
    a = (i[None, :] + (n + 1) * i[:, None]).ravel()
    b, c, d = a + 1, a + n + 1, a + n + 2
    tri = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return v, tri


def box_mesh(lo, hi, subdivisions: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned closed box with outward normals (trimesh), optionally subdivided."""
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    for _ in range(subdivisions):
        m = m.subdivide()
    return np.asarray(m.vertices), np.asarray(m.faces)


def faced_box(subdivisions: int = 3) -> Part:
    """A 60 x 40 x 25 mm box standing on z = 0, split into its 6 faces (ids 1..6: +z, -z, +x, -x,
    +y, -y), faces 1 and 2 named "top" and "bottom"."""
    v, t = box_mesh([-30, -20, 0], [30, 20, 25], subdivisions=subdivisions)
    part = make_part([(v, t)])
    n = part.normals
    fid = 1 + np.argmax(np.stack([n[:, 2], -n[:, 2], n[:, 0], -n[:, 0], n[:, 1], -n[:, 1]], 1), axis=1)
    return Part(part.vertices, part.triangles, fid.astype(np.int64), {1: "top", 2: "bottom"}, name="box")


def make_part(pieces: list[tuple[np.ndarray, np.ndarray]], name: str = "scene") -> Part:
    """Concatenate meshes into one Part, piece k getting face id k + 1."""
    verts, tris, fids, offset = [], [], [], 0
    for k, (v, t) in enumerate(pieces):
        verts.append(v)
        tris.append(t + offset)
        fids.append(np.full(len(t), k + 1))
        offset += len(v)
    return Part(np.concatenate(verts).astype(float), np.concatenate(tris).astype(np.int64),
                np.concatenate(fids).astype(np.int64), name=name)


def coincident_scanner() -> Scanner:
    """The preset with both cameras moved onto the projector's centre (one shadow-casting point)."""
    d = Scanner.preset().to_dict()
    for side in ("left", "right"):
        d["cameras"][side]["T_scanner_camera"] = np.eye(4).tolist()
    return Scanner.from_dict(d, source="<coincident>")


def small_scanner(mode: str = "stereo") -> Scanner:
    """A low-resolution scanner (cameras 240 x 150, projector 320 x 200) with the preset's geometry."""
    d = Scanner.preset().to_dict()
    d["mode"] = mode
    for side in ("left", "right"):
        cam = d["cameras"][side]
        cam["width"], cam["height"] = 240, 150
        cam["K"] = [[305.0, 0, 119.5], [0, 305.0, 74.5], [0, 0, 1]]
    p = d["projector"]
    p["width"], p["height"] = 320, 200
    p["K"] = [[417.5, 0, 159.5], [0, 417.5, 99.5], [0, 0, 1]]
    d["patterns"]["frequencies"] = [20, 26, 33]
    d["name"] = "small test scanner"
    return Scanner.from_dict(d, source="<small>")
