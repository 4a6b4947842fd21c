"""Unmodelled scene geometry: the table and the clamps that hold the part, absent from its model.

The term adds meshes to the scene: they occlude the part from the cameras, shadow it from the
projector, reflect light onto it (with inter-reflection on) and may give points off the part.
The scene's part becomes a new :class:`~vpp.simulation.part.Part` whose first ``n_part``
triangles are the scene's previous ones (``n_part`` unchanged) followed by the fixtures; the new
Part builds its own Embree scene. Face ids of the fixtures continue after the largest face id
(table first, then clamps), named ``fixture:table``, ``fixture:clamp_k``.

Geometry, from the axis-aligned bounding box [lo, hi] of the part's own triangles in the part
frame (the part frame's +z is taken as "up"):

- **table** (``table`` = 1): a horizontal square (normal +z) at z₀ = lo_z − ``table_gap_mm``,
  reaching ``table_margin_mm`` beyond the box on every side;
- **clamps**: ``clamp_count`` closed boxes standing at z₀, ``clamp_height_mm`` tall,
  ``clamp_width_mm`` along the box side they touch and ``clamp_depth_mm`` outwards, with a gap of
  ``clamp_gap_mm`` to that side. Clamp k sits on side (k₀ + k) mod 4 (+x, +y, −x, −y), k₀ drawn
  per scan, so the clamps spread over the sides; along its side a clamp sits at a uniformly drawn
  position within its share (1/m of the side, m clamps on that side), kept inside the side.
  ``clamp_start_side`` ≥ 0 fixes k₀ and ``clamp_at_k`` ≥ 0 fixes clamp k's position as that
  fraction of its share: a layout measured on the real fixture (or fitted by ``vpp diagnose``)
  instead of a drawn one.

Integer parameters are rounded to the nearest integer. Materials are preset indices in the
order matte_white (0), aluminium_milled (1), aluminium_polished (2), steel_ground (3),
anodised_black (4).

===============  =====  =======  ========  =================================================
parameter        unit   default  range     meaning
===============  =====  =======  ========  =================================================
table            0/1    1        0 – 1     1: a table plane under the part
table_gap_mm     mm     0.01     0 – 10    the table's top this far below the part's lowest z
table_margin_mm  mm     150      0 – 1000  how far the table reaches beyond the part's box
table_material   index  4        0 – 4     preset of the table (default anodised_black)
clamp_count      count  2        0 – 8     number of clamps around the part
clamp_height_mm  mm     20       0 – 200   clamp height above the table
clamp_width_mm   mm     15       1 – 200   clamp extent along the side it touches
clamp_depth_mm   mm     10       1 – 200   clamp extent outwards from that side
clamp_gap_mm     mm     0.01     0 – 10    gap between the clamp and the part's box side
clamp_material   index  3        0 – 4     preset of the clamps (default steel_ground)
clamp_start_side index  −1       −1 – 3    side of clamp 1 (0 +x, 1 +y, 2 −x, 3 −y); −1 drawn
clamp_at_k       1      −1       −1 – 1    k = 1 … 8: clamp k's place in its share; −1 drawn
===============  =====  =======  ========  =================================================

(the places are the parameters ``clamp_at_1``, ``clamp_at_2``, ``clamp_at_3``, ``clamp_at_4``, ``clamp_at_5``, ``clamp_at_6``, ``clamp_at_7``, ``clamp_at_8``)

Randomness: the start side and the positions along the sides come from the scan's ``rng`` (one
draw seeds this term's own generator), except those that the parameters fix; the draws are made
either way, so fixing one leaves the others as they were.
"""

from __future__ import annotations

import numpy as np

from vpp.simulation.materials import PRESETS, MaterialArrays
from vpp.simulation.part import Part
from vpp.simulation.terms import Param, Term, register

MAX_CLAMPS = 8
_PRESET_ORDER = ("matte_white", "aluminium_milled", "aluminium_polished", "steel_ground", "anodised_black")

# A box's 12 triangles over corners indexed by bits (x: 1, y: 2, z: 4), outward normals.
_BOX_TRIANGLES = np.array([
    [0, 2, 3], [0, 3, 1],  # z = lo
    [4, 5, 7], [4, 7, 6],  # z = hi
    [0, 1, 5], [0, 5, 4],  # y = lo
    [2, 6, 7], [2, 7, 3],  # y = hi
    [0, 4, 6], [0, 6, 2],  # x = lo
    [1, 3, 7], [1, 7, 5],  # x = hi
], np.int64)


def box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """(8, 3) vertices and (12, 3) outward-wound triangles of the axis-aligned box [lo, hi]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    bits = np.arange(8)
    v = np.stack([np.where(bits & 1, hi[0], lo[0]), np.where(bits & 2, hi[1], lo[1]),
                  np.where(bits & 4, hi[2], lo[2])], axis=1)
    return v, _BOX_TRIANGLES.copy()


def part_box(part: Part, n_part: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned box [lo, hi] of the vertices of ``part``'s first ``n_part`` triangles (all
    by default): the part's own, which the fixtures stand around."""
    own = part.vertices[np.unique(part.triangles[:n_part])]
    return own.min(axis=0), own.max(axis=0)


def _preset(index: float):
    return PRESETS[_PRESET_ORDER[int(round(index))]]


@register
class UnmodelledGeometry(Term):
    """A table and clamps that the part model lacks (see the module docstring)."""

    name = "unmodelled_geometry"
    PARAMS = {
        "table": Param("0/1", 1.0, 0.0, 1.0, "1: a table plane under the part"),
        "table_gap_mm": Param("mm", 0.01, 0.0, 10.0, "the table's top this far below the part's lowest z"),
        "table_margin_mm": Param("mm", 150.0, 0.0, 1000.0, "how far the table reaches beyond the part's box"),
        "table_material": Param("index", 4.0, 0.0, 4.0, "preset index of the table (4: anodised_black)"),
        "clamp_count": Param("count", 2.0, 0.0, MAX_CLAMPS, "number of clamps around the part"),
        "clamp_height_mm": Param("mm", 20.0, 0.0, 200.0, "clamp height above the table"),
        "clamp_width_mm": Param("mm", 15.0, 1.0, 200.0, "clamp extent along the side it touches"),
        "clamp_depth_mm": Param("mm", 10.0, 1.0, 200.0, "clamp extent outwards from that side"),
        "clamp_gap_mm": Param("mm", 0.01, 0.0, 10.0, "gap between a clamp and the part's box side"),
        "clamp_material": Param("index", 3.0, 0.0, 4.0, "preset index of the clamps (3: steel_ground)"),
        "clamp_start_side": Param("index", -1.0, -1.0, 3.0,
                                  "side of clamp 1 (0 +x, 1 +y, 2 -x, 3 -y); -1: drawn per scan"),
        **{f"clamp_at_{k}": Param("1", -1.0, -1.0, 1.0, f"clamp {k}'s place in its share of its side; "
                                  "-1: drawn per scan") for k in range(1, MAX_CLAMPS + 1)},
    }

    def fixtures(self, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator):
        """Fixture meshes around the box [lo, hi]: list of (name, vertices, triangles, material)."""
        own = np.random.default_rng(rng.integers(0, 2 ** 63))
        start = int(own.integers(4))
        u = own.random(MAX_CLAMPS)
        if round(self.clamp_start_side) >= 0:
            start = int(round(self.clamp_start_side))
        for k in range(MAX_CLAMPS):
            at = getattr(self, f"clamp_at_{k + 1}")
            if at >= 0:
                u[k] = at
        z0 = lo[2] - self.table_gap_mm
        out = []
        if round(self.table) == 1:
            m = self.table_margin_mm
            v = np.array([[lo[0] - m, lo[1] - m, z0], [hi[0] + m, lo[1] - m, z0],
                          [hi[0] + m, hi[1] + m, z0], [lo[0] - m, hi[1] + m, z0]])
            out.append(("fixture:table", v, np.array([[0, 1, 2], [0, 2, 3]], np.int64),
                        _preset(self.table_material)))
        count = int(round(self.clamp_count))
        if count and self.clamp_height_mm > 0:
            sides = (start + np.arange(count)) % 4
            w, dep, g = self.clamp_width_mm, self.clamp_depth_mm, self.clamp_gap_mm
            for k in range(count):
                s = sides[k]
                m_side = int(np.count_nonzero(sides == s))
                j = int(np.count_nonzero(sides[:k] == s))
                axis = 1 if s in (0, 2) else 0  # the side runs along y (sides ±x) or x (sides ±y)
                a, b = lo[axis], hi[axis]
                share = (b - a) / m_side
                c = a + (j + u[k]) * share
                c = float(np.clip(c, a + w / 2, b - w / 2)) if b - a > w else 0.5 * (a + b)
                blo, bhi = np.empty(3), np.empty(3)
                blo[axis], bhi[axis] = c - w / 2, c + w / 2
                out_axis = 1 - axis
                if s in (0, 1):  # +x or +y
                    blo[out_axis], bhi[out_axis] = hi[out_axis] + g, hi[out_axis] + g + dep
                else:
                    blo[out_axis], bhi[out_axis] = lo[out_axis] - g - dep, lo[out_axis] - g
                blo[2], bhi[2] = z0, z0 + self.clamp_height_mm
                v, t = box(blo, bhi)
                out.append((f"fixture:clamp_{k + 1}", v, t, _preset(self.clamp_material)))
        return out

    def scene(self, scene, rng):
        part = scene.part
        lo, hi = part_box(part, scene.n_part)
        pieces = self.fixtures(lo, hi, rng)
        if not pieces:
            return scene
        verts, tris, fids = [part.vertices], [part.triangles], [part.face_ids]
        names = dict(part.face_names)
        fid = int(part.face_ids.max()) if part.n_triangles else 0
        offset = len(part.vertices)
        mats = scene.materials
        fields = {k: [getattr(mats, k)] for k in ("base_color", "metallic", "roughness", "specular")}
        for name, v, t, mat in pieces:
            fid += 1
            verts.append(v)
            tris.append(t + offset)
            fids.append(np.full(len(t), fid, np.int64))
            names[fid] = name
            offset += len(v)
            for k in fields:
                fields[k].append(np.full(len(t), getattr(mat, k)))
        new_part = Part(np.concatenate(verts).astype(float), np.concatenate(tris).astype(np.int64),
                        np.concatenate(fids).astype(np.int64), face_names=names,
                        face_colors=dict(part.face_colors), name=part.name, source=part.source,
                        units=part.units)
        new_mats = MaterialArrays(*(np.concatenate(fields[k]) for k in
                                    ("base_color", "metallic", "roughness", "specular")))
        return scene.replace(part=new_part, materials=new_mats)
