"""Pictures of per-triangle results, ray traced with the part's own Embree scene (no OpenGL).

:func:`render_view` casts one ray per pixel from a pinhole viewpoint, colours each hit by its
triangle's colour and shades it with a headlight (Lambert, |n · d|) so that the shape reads.
:func:`picture_from_scanner` frames the part as the scanner sees it (from the projector's centre,
along the scanner's +z, wide enough to show the whole part and the measurement volume's section).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vpp.simulation.config import ScanConfig
from vpp.simulation.linalg import rotate
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner

BACKGROUND = np.array([0.96, 0.96, 0.97])


def render_view(part: Part, T_part_view: np.ndarray, colors: np.ndarray, focal_px: float,
                size: tuple[int, int], extra_lines: list[np.ndarray] | None = None,
                labels: list[tuple[np.ndarray, str]] | None = None, line_width: int = 1) -> np.ndarray:
    """(H, W, 3) uint8 image of ``part`` with per-triangle ``colors`` (T, 3) in 0–1.

    ``T_part_view`` is the viewpoint's pose (OpenCV axes: +z forward, +y down); ``focal_px`` its
    focal length; ``extra_lines`` polylines (K, 3) in the part frame drawn in dark grey;
    ``labels`` (point (3,) in the part frame, text) written at the point, kept inside the image;
    ``line_width`` in pixels.
    """
    w, h = size
    uu, vv = np.meshgrid(np.arange(w) - (w - 1) / 2, np.arange(h) - (h - 1) / 2)
    d = np.stack([uu.ravel() / focal_px, vv.ravel() / focal_px, np.ones(w * h)], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = rotate(d, T_part_view[:3, :3])
    o = np.broadcast_to(T_part_view[:3, 3], d.shape)
    hits = part.tracer.intersect(o, d)
    img = np.tile(BACKGROUND, (w * h, 1))
    hit = hits.hit
    tri = hits.tri[hit]
    shade = 0.35 + 0.65 * np.abs(np.einsum("ij,ij->i", part.normals[tri], d[hit]))
    img[hit] = np.asarray(colors, float)[tri] * shade[:, None]
    # each CAD face outlined (where neighbouring pixels show different faces, or the background):
    # faces of one orientation and colour, a top and a pocket floor, stay apart
    fid = np.full(w * h, -1, np.int64)
    fid[hit] = part.face_ids[tri]
    fid = fid.reshape(h, w)
    edge = np.zeros((h, w), bool)
    edge[:, :-1] |= fid[:, :-1] != fid[:, 1:]
    edge[:-1, :] |= fid[:-1, :] != fid[1:, :]
    edge &= fid >= 0
    img = img.reshape(h, w, 3)
    img[edge] *= 0.45
    img = (np.clip(img, 0, 1) * 255).astype(np.uint8)
    if extra_lines:
        from PIL import Image, ImageDraw

        # Lines go on their own layer and show only over the background: the part hides what is
        # behind it (a cheap depth test that keeps the part's colours readable).
        layer = Image.new("L", (w, h), 0)
        draw = ImageDraw.Draw(layer)
        inv = np.linalg.inv(T_part_view)
        for line in extra_lines:
            q = np.asarray(line, float) @ inv[:3, :3].T + inv[:3, 3]
            q = q[q[:, 2] > 1e-6]
            if len(q) < 2:
                continue
            px = q[:, :2] / q[:, 2:3] * focal_px + [(w - 1) / 2, (h - 1) / 2]
            draw.line([tuple(p) for p in px], fill=255, width=int(line_width))
        mask = (np.asarray(layer) > 0) & ~hit.reshape(h, w)
        img[mask] = (60, 60, 70)
    if labels:
        from PIL import Image, ImageDraw

        pil = Image.fromarray(img)
        draw = ImageDraw.Draw(pil)
        inv = np.linalg.inv(T_part_view)
        for point, text in labels:
            q = np.asarray(point, float) @ inv[:3, :3].T + inv[:3, 3]
            if q[2] <= 1e-6:
                continue
            x, y = q[:2] / q[2] * focal_px + [(w - 1) / 2, (h - 1) / 2]
            box = draw.textbbox((0, 0), text)
            tw, th = box[2] - box[0] + 6, box[3] - box[1] + 6
            x0, y0 = int(np.clip(x - tw / 2, 1, w - tw - 1)), int(np.clip(y - th / 2, 1, h - th - 1))
            draw.rectangle([x0, y0, x0 + tw, y0 + th], fill=(255, 255, 255), outline=(60, 60, 70))
            draw.text((x0 + 3 - box[0], y0 + 3 - box[1]), text, fill=(20, 20, 20))
        img = np.asarray(pil)
    return img


def picture_from_scanner(part: Part, scanner: Scanner, config: ScanConfig, colors: np.ndarray,
                         path: str | Path, title: str = "", legend: list[tuple[str, tuple]] | None = None,
                         width: int = 800) -> None:
    """Write a PNG of the part coloured per triangle, seen from the scanner's projector centre."""
    from PIL import Image

    view = config.T_part_scanner.copy()
    vol = scanner.measurement_volume
    # Frame the part's bounding box corners and the volume's section at the part's depth.
    box = np.array([[x, y, z] for x in part.bounds[:, 0] for y in part.bounds[:, 1] for z in part.bounds[:, 2]])
    pts = config.to_scanner(box)
    pts = pts[pts[:, 2] > 1.0]
    corners = vol.corners(scale=1.0)
    slope_part = np.abs(pts[:, :2] / pts[:, 2:3]).max(axis=0) if len(pts) else np.zeros(2)
    slope_vol = np.abs(corners[:, :2] / corners[:, 2:3]).max(axis=0)
    slope = np.maximum(slope_part, slope_vol) * 1.08
    height = max(2, int(round(width * slope[1] / slope[0])))
    focal = (width / 2) / slope[0]
    lines = []
    c = config.to_part(corners)
    for ring in (c[:4], c[4:]):
        lines.append(np.vstack([ring, ring[:1]]))
    img = render_view(part, view, colors, focal, (width, height), lines)
    Image.fromarray(annotated(img, title, legend)).save(path)


def annotated(img: np.ndarray, title: str = "", legend: list[tuple[str, tuple]] | None = None) -> np.ndarray:
    """``img`` (H, W, 3) uint8 with a title line and a colour legend (label, RGB in 0–1) in its
    top-left corner."""
    from PIL import Image, ImageDraw

    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    y = 6
    if title:
        draw.text((8, y), title, fill=(20, 20, 20))
        y += 16
    for label, rgb in legend or []:
        draw.rectangle([8, y + 2, 18, y + 12], fill=tuple(int(255 * x) for x in rgb))
        draw.text((24, y), label, fill=(20, 20, 20))
        y += 16
    return np.asarray(pil)


def colormap(values: np.ndarray) -> np.ndarray:
    """(N,) values in 0–1 to (N, 3) colours (a perceptually ordered blue–yellow ramp); NaN grey."""
    stops = np.array([[0.27, 0.00, 0.33], [0.23, 0.32, 0.55], [0.13, 0.57, 0.55],
                      [0.37, 0.79, 0.38], [0.99, 0.91, 0.14]])
    v = np.asarray(values, float)
    out = np.full((len(v), 3), 0.6)
    ok = np.isfinite(v)
    x = np.clip(v[ok], 0, 1) * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[:, None]
    out[ok] = stops[i] * (1 - f) + stops[i + 1] * f
    return out
