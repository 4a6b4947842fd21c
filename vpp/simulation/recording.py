"""Recording folders (DESIGN.md): ``config.json`` (the nominal pose), ``points.ply`` (float x y z in
the scanner frame, optional ``intensity``) and optionally the camera images ``left_NN.png``,
``right_NN.png`` in pattern order (13 fringe patterns, then the flat one).

A simulated recording may carry ``simulation.json`` beside them (terms, seed, resolution): it
documents how the recording was made and is never read back by the diagnosis.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from vpp.errors import ConfigError, RecordingError
from vpp.simulation.config import ScanConfig


@dataclass
class Recording:
    """A scan's outputs as a scanner delivers them.

    Attributes:
        config: the nominal scan configuration.
        points: (N, 3) float64, scanner frame, mm.
        intensity: (N,) or None, flat-light DN.
        images: camera name → (K, H, W) uint8, or empty.
        meta: free-form description (``simulation.json``), not used by any computation.
        source: the folder it was read from.
    """

    config: ScanConfig
    points: np.ndarray
    intensity: np.ndarray | None = None
    images: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    source: str = "<memory>"

    def points_in_part(self) -> np.ndarray:
        """(N, 3) the points in the part frame at the nominal pose."""
        return self.config.to_part(self.points)

    def save(self, folder: str | Path, images: bool = True) -> None:
        from PIL import Image

        from vpp.simulation.plyio import write_points_ply

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.config.save(folder / "config.json")
        write_points_ply(folder / "points.ply", self.points, self.intensity)
        if images:
            for cam, stack in self.images.items():
                for k, img in enumerate(stack):
                    Image.fromarray(np.asarray(img, np.uint8)).save(folder / f"{cam}_{k:02d}.png")
        if self.meta:
            (folder / "simulation.json").write_text(json.dumps(self.meta, indent=2) + "\n")

    @classmethod
    def load(cls, folder: str | Path, with_images: bool = False, allow_empty: bool = False) -> "Recording":
        from vpp.simulation.plyio import read_points_ply

        folder = Path(folder)
        if not folder.is_dir():
            raise RecordingError(f"{folder}: not a recording folder (no such directory)")
        if not (folder / "config.json").is_file():
            raise RecordingError(f"{folder}: no config.json in the recording")
        try:
            config = ScanConfig.load(folder / "config.json")
        except ConfigError as exc:
            raise RecordingError(str(exc)) from None
        ply = folder / "points.ply"
        if not ply.is_file():
            raise RecordingError(f"{folder}: no points.ply in the recording")
        try:
            points, intensity = read_points_ply(ply)
        except ValueError as exc:
            raise RecordingError(f"{ply}: {exc}") from None
        meta: dict = {}
        finite = np.isfinite(points).all(axis=1)
        if not finite.all():
            # a scanner writes NaN for the pixels it could not decode (an organised cloud): those
            # are not points, and are dropped (counted in meta)
            meta["non_finite_points_dropped"] = int((~finite).sum())
            points = points[finite]
            intensity = None if intensity is None else intensity[finite]
        if len(points) == 0 and not allow_empty:   # (a scan that acquired nothing: ``allow_empty``)
            raise RecordingError(f"{ply}: the point cloud is empty"
                                 + (" (every point has NaN or infinite coordinates)" if meta else ""))
        images: dict[str, np.ndarray] = {}
        if with_images:
            from PIL import Image

            for cam in ("left", "right"):
                files = sorted(folder.glob(f"{cam}_[0-9][0-9].png"))
                if files:
                    images[cam] = np.stack([np.asarray(Image.open(f)) for f in files])
        return cls(config, points, intensity, images, meta, str(folder))


def load_recordings(folder: str | Path, notes: Callable[[str], None] | None = None) -> list["Recording"]:
    """The recordings in ``folder``: the folder itself when it is one (it holds config.json), else
    every sub-folder holding a config.json or a points.ply, in name order. A recording with no
    point (a glossy part the scanner acquired nothing of) is one: an outcome, not a broken file.
    ``notes`` hears of the sub-folders skipped and of points with NaN coordinates dropped."""
    note = notes or (lambda m: None)
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(f"{folder}: not a folder of recordings (no such directory)")
    if (folder / "config.json").is_file():
        recs = [Recording.load(folder, allow_empty=True)]
        _note_dropped(recs, note)
        return recs
    subs = sorted(p for p in folder.iterdir()
                  if p.is_dir() and ((p / "config.json").is_file() or (p / "points.ply").is_file()))
    # recording folders one level deeper are not read: say so, rather than use fewer recordings
    deeper = sorted(p.name for p in folder.iterdir() if p.is_dir() and p not in subs
                    and any(q.is_dir() and (q / "config.json").is_file() for q in p.iterdir()))
    if deeper:
        raise RecordingError(f"{folder}: {', '.join(deeper)} {'holds' if len(deeper) == 1 else 'hold'} recording "
                             "folders of its own, which are not read: give that folder, or put every recording "
                             "folder directly in this one")
    if not subs:
        raise RecordingError(f"{folder}: no recording folders in it (expected sub-folders with "
                             "config.json and points.ply)")
    others = sorted(p.name for p in folder.iterdir() if p.is_dir() and p not in subs and not p.name.startswith("."))
    if others:
        note(f"{folder}: {', '.join(others)}: no config.json or points.ply, not {'a recording' if len(others) == 1 else 'recordings'}: skipped")
    recs = [Recording.load(p, allow_empty=True) for p in subs]
    _note_dropped(recs, note)
    return recs


def _note_dropped(recs: list["Recording"], note) -> None:
    for r in recs:
        n = r.meta.get("non_finite_points_dropped")
        if n:
            note(f"{r.source}: {n} points with NaN or infinite coordinates dropped (pixels the scanner did not "
                 f"decode), {len(r.points)} kept")
