"""The reality twin: every term on, nuisance drawn per scan from one seeded distribution."""

import numpy as np

from conftest import EXAMPLES
from scenes import small_scanner
from vpp.coverage.label import label_recording
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.terms import TERMS
from vpp.simulation.twin import RealityTwin, draw_nuisance
from vpp.simulation.virtual import VirtualScanner


def test_every_term_is_on_and_draws_are_seeded():
    a, fa = draw_nuisance(3)
    b, fb = draw_nuisance(3)
    c, fc = draw_nuisance(4)
    assert a == b and fa == fb and a != c
    assert {e["type"] for e in a} == set(TERMS)
    for seed in range(20):
        entries, factor = draw_nuisance(seed)
        pose = next(e for e in entries if e["type"] == "pose_error")
        assert 0.1 <= pose["translation_mm"] <= 1.0 and 0.85 <= factor <= 1.15


def test_twin_recordings_differ_from_the_nominal_simulation():
    part = load_part(EXAMPLES / "pocket" / "part.step", edge_length=3.0)
    scanner = small_scanner()
    cfg = ScanConfig.load(EXAMPLES / "pocket" / "config.json")
    nominal = VirtualScanner(scanner, seed=0).scan(part, cfg)
    twin = RealityTwin(scanner, seed=0).scan(part, cfg)
    again = RealityTwin(scanner, seed=0).scan(part, cfg)
    assert np.array_equal(twin.points, again.points)  # seeded end to end
    _, cov_n, reg_n = label_recording(part, scanner, nominal.recording())
    _, cov_t, reg_t = label_recording(part, scanner, twin.recording())
    # the robot missed the pose: ICP finds a correction, and it brings the points onto the surface
    from vpp.simulation.geometry import MeshDistance
    from vpp.simulation.linalg import transform

    md = MeshDistance(part.vertices, part.triangles)
    raw = twin.recording().points_in_part()
    before = np.median(md.distance(raw))
    after = np.median(md.distance(transform(raw, reg_t.T)))
    assert reg_n.translation_mm < 0.05 and reg_t.translation_mm > 0.05
    assert after < 0.5 * before
    assert (cov_n != cov_t).mean() > 0.01


def test_one_setup_shares_materials_and_fixtures_but_not_pose_errors():
    part = load_part(EXAMPLES / "pocket" / "part.step", edge_length=3.0)
    scanner = small_scanner()
    cfg = ScanConfig.load(EXAMPLES / "pocket" / "config.json")
    a = RealityTwin(scanner, seed=11, setup_seed=5)
    b = RealityTwin(scanner, seed=12, setup_seed=5)
    c = RealityTwin(scanner, seed=11, setup_seed=6)
    sa, sb, sc = (t.build_scene(part, cfg) for t in (a, b, c))
    # the part's per-face materials, the micro-geometry and the clamps are the setup's
    assert np.array_equal(sa.materials.roughness, sb.materials.roughness)
    assert np.array_equal(sa.materials.base_color, sb.materials.base_color)
    assert sa.n_part == sb.n_part and len(sa.part.triangles) == len(sb.part.triangles)
    assert not np.array_equal(sa.materials.roughness[:sa.n_part], sc.materials.roughness[:sc.n_part])
    # ... while the robot misses each pose afresh, and the LED drifts per scan
    assert not np.allclose(sa.T_part_scanner, sb.T_part_scanner)
    assert a.exposure_factor != b.exposure_factor
    ta = {e["type"]: e for e in a.entries}
    tb = {e["type"]: e for e in b.entries}
    assert ta["micro_geometry"] == tb["micro_geometry"] and ta["pose_error"] != tb["pose_error"]
    # without a setup seed every draw is the scan's own, as before
    legacy = RealityTwin(scanner, seed=11)
    assert legacy.entries == draw_nuisance(11)[0]
    assert np.array_equal(legacy.build_scene(part, cfg).materials.roughness,
                          RealityTwin(scanner, seed=11).build_scene(part, cfg).materials.roughness)
