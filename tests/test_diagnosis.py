import json
from pathlib import Path

import numpy as np
import pytest

from conftest import EXAMPLES
from scenes import grid_plane, make_part

from vpp.diagnosis import diagnose, load_recordings
from vpp.diagnosis.compare import NearestTriangles, f_beta, iou
from vpp.diagnosis.concealed import EFFECTS, concealed_recordings, hidden_params, tilted_configs
from vpp.diagnosis.explain import FIT_SPECS
from vpp.diagnosis.locate import locate, triangle_adjacency
from vpp.errors import RecordingError
from vpp.simulation.config import ScanConfig
from vpp.simulation.geometry import MeshDistance
from vpp.simulation.part import load_part
from vpp.simulation.plyio import write_points_ply
from vpp.simulation.recording import Recording
from vpp.simulation.scanner import Scanner
from vpp.simulation.terms import TERMS, make_term
from vpp.simulation.virtual import VirtualScanner

STAIR_TOP_STEP = 5  # face id of the stair's top step (z = 34), vpp/data/examples/README.md


@pytest.fixture(scope="module")
def stair():
    part = load_part(EXAMPLES / "stair" / "part.step", edge_length=1.0)
    base = ScanConfig.load(EXAMPLES / "stair" / "config.json")
    return part, Scanner.preset(), base


def _recordings(stair, effect, n=2, seed=3, scale=0.25):
    part, scanner, base = stair
    rng = np.random.default_rng(seed)
    configs = tilted_configs(part, base, n, rng)
    entry = None if effect == "none" else {"type": effect, **hidden_params(effect, rng)}
    return concealed_recordings(part, scanner, entry, configs, seed=5000 + seed, scale=scale,
                                name=f"case-{effect}")


# -- pieces ------------------------------------------------------------------------------------

def test_nearest_triangles_match_the_exhaustive_search(stair, rng):
    part = stair[0]
    idx = rng.choice(part.n_triangles, 2000, replace=False)
    pts = part.barycentres[idx] + rng.normal(0, 0.8, (2000, 3))
    d_ref, _ = MeshDistance(part.vertices, part.triangles).nearest(pts, 3.0)
    d, tri = NearestTriangles(part.vertices, part.triangles).nearest(pts, 3.0)
    assert np.array_equal(np.isfinite(d), np.isfinite(d_ref))
    ok = np.isfinite(d)
    assert np.mean(np.abs(d[ok] - d_ref[ok]) < 1e-9) > 0.995
    assert np.all(d[ok] >= d_ref[ok] - 1e-12)


def test_f_beta_and_iou_closed_form():
    truth = np.array([1, 1, 1, 1, 0, 0], bool)
    pred = np.array([1, 1, 0, 0, 1, 0], bool)
    p, r, b2 = 2 / 3, 2 / 4, 0.5
    assert f_beta(truth, pred) == pytest.approx((1 + b2) * p * r / (b2 * p + r))
    assert iou(truth, pred) == pytest.approx(2 / 5)
    assert f_beta(np.zeros(3, bool), np.zeros(3, bool)) == 1.0


def test_regions_are_connected_components_with_area_shares():
    part = make_part([grid_plane(20.0, 1.0)])            # 400 squares, 800 triangles of 0.5 mm²
    c = part.barycentres
    a = (c[:, 0] < -6) & (c[:, 1] < -6)                  # a 4 x 4 mm corner: 16 mm²
    b = (c[:, 0] > 5) & (np.abs(c[:, 1]) < 2)            # a 5 x 4 mm strip: 20 mm²
    regions = locate(part, {"missed": a | b, "unexpected": np.zeros(part.n_triangles, bool),
                            "off_surface": np.zeros(part.n_triangles, bool)})
    assert [r.kind for r in regions] == ["missed", "missed"]
    assert [r.area_mm2 for r in regions] == pytest.approx([20.0, 16.0])
    assert [r.share for r in regions] == pytest.approx([20 / 36, 16 / 36])
    assert regions[0].faces == pytest.approx({1: 20.0})
    assert triangle_adjacency(part).sum() == 2 * (3 * 800 - 4 * 20) / 2  # interior edges, twice


def test_fit_specs_cover_every_term_and_stay_in_range():
    from types import SimpleNamespace

    sim = SimpleNamespace(depth=219.0)  # what to_term reads of the simulator
    assert set(FIT_SPECS) == set(TERMS) == set(EFFECTS)
    for spec in FIT_SPECS.values():
        # a few parameters, except the fixture layout that is measured (vpp.diagnosis.fixtures)
        assert 1 <= len(spec.params) <= 3 or spec.candidates is not None
        corners = [tuple(p.lo for p in spec.params), tuple(p.hi for p in spec.params)] + list(spec.grid)
        for values in corners:
            entry = spec.entry(values)
            make_term(entry if spec.to_term is None else spec.to_term(entry, values, sim))  # in range
        for p in spec.params:
            for v in (p.lo, 0.5 * (p.lo + p.hi), p.hi):
                assert p.from_unit(p.to_unit(v)) == pytest.approx(round(v) if p.integer else v)


# -- bad input ---------------------------------------------------------------------------------

def test_bad_recordings_raise_one_line_naming_the_folder(stair, tmp_path):
    part, scanner, base = stair
    good = VirtualScanner(scanner, seed=1, scale=0.2).scan(part, base).recording()
    far = np.array(base.T_part_scanner)
    far[2, 3] += 900.0                                    # the part far beyond the measuring range
    cases = {
        "empty": Recording(base, np.zeros((0, 3)), source="data/empty"),
        "pose": Recording(ScanConfig(np.full((4, 4), np.nan)), good.points, source="data/nopose"),
        "away": Recording(base, good.points + [0.0, 0.0, 40.0], source="data/away"),
        "outside": Recording(ScanConfig(far), good.points, source="data/outside"),
    }
    for name, rec in cases.items():
        with pytest.raises(RecordingError) as err:
            diagnose(part, scanner, [rec])
        msg = str(err.value)
        assert rec.source in msg and "\n" not in msg, (name, msg)
    with pytest.raises(RecordingError):
        diagnose(part, scanner, [])
    folder = tmp_path / "rec_without_pose"
    good.save(folder, images=False)
    (folder / "config.json").write_text(json.dumps({"exposure_us": 500}))
    with pytest.raises(RecordingError, match="rec_without_pose"):
        load_recordings(folder)
    (tmp_path / "nothing").mkdir()
    with pytest.raises(RecordingError, match="nothing: no recording folders"):
        load_recordings(tmp_path / "nothing")
    empty = tmp_path / "set" / "rec_empty"
    good.save(tmp_path / "set" / "rec_good", images=False)
    good.save(empty, images=False)
    write_points_ply(empty / "points.ply", np.zeros((0, 3)))
    # a scan that acquired nothing is read (an outcome beside the others), and alone refused
    both = load_recordings(tmp_path / "set")
    assert [len(r.points) > 0 for r in both] == [False, True]
    with pytest.raises(RecordingError, match="rec_empty: no recorded point in it"):
        diagnose(part, scanner, both[:1])
    (empty / "points.ply").unlink()
    (empty / "config.json").unlink()
    said: list[str] = []
    assert len(load_recordings(tmp_path / "set", notes=said.append)) == 1
    assert said == [f"{tmp_path / 'set'}: rec_empty: no config.json or points.ply, not a recording: skipped"]
    # NaN coordinates (a scanner's undecoded pixels in an organised cloud) are dropped, and said
    nan = tmp_path / "nan" / "rec_nan"
    good.save(nan, images=False)
    pts = np.concatenate([good.points, np.full((7, 3), np.nan), good.points[:1] + [np.inf, 0.0, 0.0]])
    write_points_ply(nan / "points.ply", pts)
    said.clear()
    (rec,) = load_recordings(tmp_path / "nan", notes=said.append)
    assert np.allclose(rec.points, good.points, atol=1e-3) and "8 points with NaN or infinite coordinates dropped" in said[0]
    write_points_ply(nan / "points.ply", np.full((3, 3), np.nan))
    with pytest.raises(RecordingError, match="empty .every point has NaN"):
        Recording.load(nan)
    # recordings one level deeper are not silently left out
    good.save(tmp_path / "set" / "more" / "rec_deep", images=False)
    with pytest.raises(RecordingError, match="more holds recording folders of its own"):
        load_recordings(tmp_path / "set")


def test_recordings_of_a_finer_camera_are_thinned_to_the_simulations_density(stair):
    """Recordings at twice the simulation's resolution (4× its points) are thinned to a quarter
    of their points, seeded; recordings at the simulation's resolution are left as they are."""
    from vpp.diagnosis.diagnose import match_density

    part, scanner, base = stair
    fine = _recordings(stair, "none", n=2, scale=0.5)
    thinned, keep = match_density(part, scanner, fine, 0.25, seed=1)
    assert keep == 0.25
    for a, b in zip(fine, thinned):
        assert len(b.points) == round(0.25 * len(a.points)) and b.source == a.source
        rows = {tuple(p) for p in np.round(a.points, 9)}
        assert all(tuple(p) in rows for p in np.round(b.points, 9))          # a subset of its points
    again, _ = match_density(part, scanner, fine, 0.25, seed=1)
    assert all(np.array_equal(a.points, b.points) for a, b in zip(thinned, again))
    same = _recordings(stair, "none", n=2, scale=0.25)
    assert match_density(part, scanner, same, 0.25, seed=1) == (same, 1.0)
    # an effect that costs 70 % of the surface (ambient light washing out whole regions) leaves
    # the finer camera's spacing where points remain: still thinned (its count, 1.2× the
    # simulation's, would not have said so)
    cut = []
    for r in fine:
        x = r.points_in_part()[:, 0]
        cut.append(Recording(r.config, r.points[x <= np.quantile(x, 0.3)], source=r.source))
    assert match_density(part, scanner, cut, 0.25, seed=1)[1] == 0.25
    # points on the table and the clamps are not the camera's resolution: a scene of 10× the
    # part's points in front of the scanner, 20 mm and more off the part, thins nothing
    rng = np.random.default_rng(2)
    scene = []
    for r in same:
        lo, hi = part.bounds
        table = np.column_stack([rng.uniform(lo[0] - 80, hi[0] + 80, 10 * len(r.points)),
                                 rng.uniform(lo[1] - 80, hi[1] + 80, 10 * len(r.points)),
                                 np.full(10 * len(r.points), lo[2] - 20.0)])
        scene.append(Recording(r.config, np.vstack([r.points, r.config.to_scanner(table)]), source=r.source))
    assert match_density(part, scanner, scene, 0.25, seed=1) == (scene, 1.0)


# -- the diagnosis -----------------------------------------------------------------------------

def test_control_is_none_and_reports(stair, tmp_path):
    part, scanner, _ = stair
    d = diagnose(part, scanner, _recordings(stair, "none", n=2, scale=0.2), out_dir=tmp_path, scale=0.2)
    assert d.effect == "none"
    out = json.loads((tmp_path / "diagnosis.json").read_text())
    assert out["effect"] == "none" and {"located", "ranking", "fit", "effect"} <= set(out)
    html = (tmp_path / "report.html").read_text()
    assert "data:image/png;base64," in html and (tmp_path / "mismatch_before_0.png").is_file()


def test_a_scene_with_most_points_off_the_part_is_compared_not_refused(stair):
    """A recording whose points are mostly the scene (30× the part's points on a table 20 mm
    below it): its part is still in it, so it is compared (the off-part share differs) rather
    than refused as not overlapping; one with no point on the part still is."""
    part, scanner, _ = stair
    rec = _recordings(stair, "none", n=1, scale=0.2)[0]
    lo, hi = part.bounds
    rng = np.random.default_rng(4)
    n = 30 * len(rec.points)
    table = np.column_stack([rng.uniform(lo[0] - 150, hi[0] + 150, n), rng.uniform(lo[1] - 150, hi[1] + 150, n),
                             np.full(n, lo[2] - 20.0)])
    scene = Recording(rec.config, np.vstack([rec.points, rec.config.to_scanner(table)]), source="scene/rec0")
    d = diagnose(part, scanner, [scene], terms=(), scale=0.2)
    assert d.comparison[0]["off_part"] > 0.5 and d.settings["points_kept"] == 1.0
    assert d.comparison[0]["registration_correction_mm"] < 0.2 and len(d.comparison[0]["registration_T"]) == 4
    with pytest.raises(RecordingError, match="do not overlap"):
        diagnose(part, scanner, [Recording(rec.config, rec.config.to_scanner(table), source="table/rec0")],
                 terms=(), scale=0.2)


def test_located_regions_name_the_mismatching_face(stair):
    part, scanner, base = stair
    # The real top step is matte white, the model says milled aluminium: a whole face differs.
    real = ScanConfig(base.T_part_scanner, base.exposure_us, {STAIR_TOP_STEP: "matte_white"})
    scan = VirtualScanner(scanner, seed=11, scale=0.25).scan(part, real)
    rec = Recording(base, scan.points, scan.intensity, source="painted/rec0")
    d = diagnose(part, scanner, [rec], terms=())
    top = d.located[0]
    assert top["kind"] in ("unexpected", "missed")
    assert top["faces"][0]["id"] == STAIR_TOP_STEP
    assert top["share"] > 0.3 and top["faces"][0]["fraction_of_face"] > 0.3
    assert sum(r["share"] for r in d.located) == pytest.approx(1.0, abs=1e-3)


#: Each effect against the term most easily mistaken for it (the full ranking is the slow test).
SMALL_CASES = [("interreflection", ("ambient_light",)), ("ambient_light", ("material_mismatch",)),
               ("defocus", ("subsurface",)), ("subsurface", ("defocus",)),
               ("lens_distortion", ("pose_error",)), ("pose_error", ("lens_distortion",)),
               ("micro_geometry", ("material_mismatch",)), ("unmodelled_geometry", ("interreflection",)),
               ("material_mismatch", ("ambient_light",))]
#: the small cases of 40–50 s each on 2 cores (session 23), kept out of the default run so that the
#: suite stays under 15 minutes; `-m slow` runs them with the full rankings
SLOW_SMALL = {"defocus", "subsurface", "lens_distortion", "pose_error", "micro_geometry"}


@pytest.mark.parametrize("effect, rivals", [pytest.param(e, r, marks=pytest.mark.slow) if e in SLOW_SMALL else (e, r)
                                            for e, r in SMALL_CASES])
def test_small_case_finds_the_hidden_effect(stair, effect, rivals):
    part, scanner, _ = stair
    d = diagnose(part, scanner, _recordings(stair, effect, n=3, scale=0.25), terms=(effect,) + rivals,
                 refine_evals=0, scale=0.25)
    assert d.effect == effect, d.reason
    assert "unexplained" not in d.fit, d.reason        # one effect, and its fit explains it


@pytest.mark.slow
@pytest.mark.parametrize("effect", EFFECTS)
def test_every_effect_is_found_among_all_terms(stair, effect):
    part, scanner, _ = stair
    d = diagnose(part, scanner, _recordings(stair, effect, n=3, seed=21))
    assert d.effect == effect, d.reason
    assert d.fit["after"]["discrepancy"] < d.fit["before"]["discrepancy"]


def test_every_effect_has_a_small_case():
    assert sorted(e for e, _ in SMALL_CASES) == sorted(EFFECTS)


@pytest.mark.slow
def test_a_fit_that_leaves_much_of_the_mismatch_says_so(stair):
    """Ambient light and a 1 mm pose error at once, the diagnosis asked about ambient light only:
    it names ambient light and says that after its fit the mismatch is still many times the
    noise, something else differing too."""
    from vpp.simulation.terms import make_term

    part, scanner, base = stair
    configs = tilted_configs(part, base, 3, np.random.default_rng(8))
    terms = [make_term({"type": "ambient_light", "lux": 40000.0}),
             make_term({"type": "pose_error", "translation_mm": 1.0, "rotation_deg": 0.1})]
    recs = []
    for i, cfg in enumerate(configs):
        rec = VirtualScanner(scanner, terms=terms, seed=900 + 7 * i, scale=0.25).scan(part, cfg).recording()
        rec.images, rec.source = {}, f"two-effects/rec{i}"
        recs.append(rec)
    d = diagnose(part, scanner, recs, terms=("ambient_light",), refine_evals=0, scale=0.25)
    assert d.effect == "ambient_light", d.reason
    assert d.fit["unexplained"] > 0 and "something else differs too" in d.reason, d.reason
