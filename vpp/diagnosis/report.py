"""What ``vpp diagnose`` writes: ``diagnosis.json``, ``report.html`` (self-contained) and pictures.

Pictures (``mismatch_before_<i>.png``, ``mismatch_after_<i>.png``, one pair per recording, at most
:data:`MAX_PICTURES`) show the part from the recording's scanner pose, each visible triangle
coloured by how recording and simulation agree: covered by both, by neither, missed (predicted,
not recorded: red) or unexpected (recorded, not predicted: blue). "Before" is the nominal
simulation, "after" the winning term fitted on the other recordings. The HTML embeds them as
base64 PNG so that it can be mailed on its own.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from vpp.diagnosis.compare import Observation

MAX_PICTURES = 3
COLOURS = {
    "not visible": (0.86, 0.86, 0.86),
    "covered by both": (0.55, 0.75, 0.55),
    "covered by neither": (0.62, 0.64, 0.70),
    "missed (predicted, not recorded)": (0.88, 0.18, 0.16),
    "unexpected (recorded, not predicted)": (0.16, 0.36, 0.92),
}


def mismatch_colours(rec: Observation, sim: Observation) -> np.ndarray:
    """(T, 3) per-triangle colours of :data:`COLOURS`."""
    c = np.tile(COLOURS["not visible"], (len(rec.visible), 1))
    v = rec.visible
    c[v & rec.covered & sim.covered] = COLOURS["covered by both"]
    c[v & ~rec.covered & ~sim.covered] = COLOURS["covered by neither"]
    c[v & sim.covered & ~rec.covered] = COLOURS["missed (predicted, not recorded)"]
    c[v & rec.covered & ~sim.covered] = COLOURS["unexpected (recorded, not predicted)"]
    return c


def write_outputs(diag, part, scanner, recordings, sim, recs, noms, results, out: Path) -> None:
    """Pictures and report.html (diagnosis.json comes last, from :func:`write_json`)."""
    from vpp.diagnosis.explain import FIT_SPECS
    from vpp.simulation.picture import picture_from_scanner

    out.mkdir(parents=True, exist_ok=True)
    legend = list(COLOURS.items())
    pictures = {}
    for i in range(min(len(recs), MAX_PICTURES)):
        name = f"mismatch_before_{i}.png"
        picture_from_scanner(part, scanner, recordings[i].config, mismatch_colours(recs[i], noms[i]),
                             out / name, title=f"{Path(recordings[i].source).name}: nominal simulation", legend=legend)
        pictures[f"before_{i}"] = name
        if diag.effect != "none":
            res = results[diag.effect]
            spec = FIT_SPECS[diag.effect]
            fold = next(f for f in res.folds if f["held_out"] == i)
            after = noms[i] if fold["off"] else sim.observe(sim.entry_for(spec, fold["values"], i), i,
                                                              spec.register, draw=spec.draw(fold["values"]))
            name = f"mismatch_after_{i}.png"
            picture_from_scanner(part, scanner, recordings[i].config, mismatch_colours(recs[i], after),
                                 out / name, title=f"{Path(recordings[i].source).name}: {diag.effect} fitted "
                                                   + ("on the others" if len(recs) > 1 else "on it"),
                                 legend=legend)
            pictures[f"after_{i}"] = name
    diag.pictures = pictures
    (out / "report.html").write_text(render_html(diag, out))


def write_json(diag, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "diagnosis.json").write_text(json.dumps(_plain(diag.to_dict()), indent=2) + "\n")


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" style="max-width:48%;margin:4px">'


def _table(rows: list[list], head: list[str]) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    return str(v)


def render_html(diag, out: Path) -> str:
    d = diag.to_dict()
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>vpp diagnosis</title>",
             "<style>body{font-family:sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse;"
             "margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px}th{background:#eee}"
             "</style></head><body>",
             f"<h1>Mismatch diagnosis: {html.escape(diag.effect)}</h1>",
             f"<p>{html.escape(diag.reason)}</p>"]
    fit = d["fit"]
    if "before" in fit:
        one = len(d["settings"].get("recordings", [])) == 1
        parts.append("<h2>Fit on one recording (fitted and scored on it: no held-out check)</h2>" if one
                     else "<h2>Fit on held-out recordings</h2>")
        rows = [[k, _fmt(fit["before"][k]), _fmt(fit["after"][k])] for k in fit["before"]]
        parts.append(_table(rows, ["measure", "before (nominal)", "after (fitted)"]))
        parts.append(f"<p>Excess discrepancy removed: {fit['mismatch_removed']:.0%}; coverage mismatch "
                     f"area removed: {fit['mismatch_area_removed']:.0%}"
                     + (f"; left unexplained: {fit['unexplained']:.3g}" if "unexplained" in fit else "") + ".</p>")
        parts.append("<p>Fβ, IoU and the mismatch area compare one scan with one simulation triangle by "
                     "triangle. On glossy metal both are random where a face sits at the edge of saturation or of "
                     "the specular lobe (two simulations of the same physics with other seeds differ there too), "
                     "so they can fall while the discrepancy, which compares the statistics of coverage, point "
                     "distances and counts, falls; a geometric term (pose error) moves points, not coverage.</p>")
    parts.append("<h2>Ranking (held-out gain in discrepancy)</h2>")
    parts.append(_table([[r["effect"], _fmt(r["score"]), r["stage"], _fmt(r["parameters"]),
                          ", ".join(f["name"] for f in r["faces"]), _fmt((r["hint"] or {}).get("strength", ""))]
                         for r in d["ranking"]],
                        ["effect", "score", "stage", "parameters", "faces improved", "evidence"]))
    parts.append(f"<p>Noise of the comparison (nominal vs nominal, other seed): "
                 f"{d['noise']['discrepancy']:.3f}; a term needs a gain of {d['noise']['threshold']:.3f}.</p>")
    parts.append("<h2>Where (regions of mismatch)</h2>")
    parts.append(_table([[r["kind"], _fmt(r["area_mm2"]), f"{r['share']:.1%}",
                          ", ".join(f"{f['name']} ({f['area_mm2']:.1f} mm²)" for f in r["faces"][:4])]
                         for r in d["located"][:30]], ["kind", "area mm²", "share", "faces"]))
    parts.append("<h2>Pictures</h2>")
    n_rec = len(d["comparison"])
    shown = len({k.split("_")[-1] for k in diag.pictures})
    parts.append(f"<p>Each recording's visible triangles from its scanner pose: recorded against simulated "
                 + ("coverage, before (left) and after the fit (right)" if diag.effect != "none"
                    else "coverage (the nominal simulation)")
                 + (f"; the first {shown} of the {n_rec} recordings" if shown < n_rec else "") + ".</p>")
    for key in sorted(diag.pictures, key=lambda k: (int(k.split("_")[-1]), k != f"before_{k.split('_')[-1]}")):
        parts.append(_img(out / diag.pictures[key]))
    parts.append("<h2>Evidence (cheap signs, not used to decide)</h2>")
    parts.append(_table([[k, _fmt(v["strength"]), v["reason"]] for k, v in d["evidence"].items()],
                        ["term", "strength", "reason"]))
    parts.append("<h2>Per recording, against the nominal simulation</h2>")
    keys = ["f_beta", "iou", "total", "coverage", "count", "off_surface", "off_part", "residual", "pose"]
    parts.append(_table([[c["recording"]] + [_fmt(c[k]) for k in keys] for c in d["comparison"]],
                        ["recording"] + keys))
    parts.append(f"<p>{d['simulations']} simulations, {d['seconds']:.0f} s.</p></body></html>")
    return "\n".join(parts)
