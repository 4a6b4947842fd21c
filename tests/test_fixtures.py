"""Fixture layouts: the unmodelled-geometry term placed by its parameters, and the layout that
the diagnosis measures from points off the part (vpp.diagnosis.fixtures)."""

from __future__ import annotations

import numpy as np
import pytest

from vpp.diagnosis.fixtures import layouts, measure_sides
from vpp.simulation.terms import make_term
from vpp.simulation.terms.unmodelled_geometry import UnmodelledGeometry

LO, HI = np.array([-40.0, -20.0, 0.0]), np.array([40.0, 20.0, 30.0])


def _clamp_boxes(term) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(v.min(0), v.max(0)) for name, v, _, _ in term.fixtures(LO, HI, np.random.default_rng(3))
            if name.startswith("fixture:clamp")]


def test_fixed_layout_places_the_clamps_where_told():
    term = UnmodelledGeometry(clamp_count=2, clamp_height_mm=25, clamp_start_side=1, clamp_at_1=0.25,
                              clamp_at_2=0.75)
    (lo1, hi1), (lo2, hi2) = _clamp_boxes(term)
    # clamp 1 on +y, centred a quarter along x; clamp 2 on -x, three quarters along y
    assert 0.5 * (lo1[0] + hi1[0]) == pytest.approx(-40 + 0.25 * 80)
    assert lo1[1] == pytest.approx(20.01) and hi1[1] == pytest.approx(30.01)
    assert 0.5 * (lo2[1] + hi2[1]) == pytest.approx(-20 + 0.75 * 40)
    assert hi2[0] == pytest.approx(-40.01) and hi2[2] == pytest.approx(24.99)
    # fixing one clamp leaves the drawn place of the other as it was
    drawn = _clamp_boxes(UnmodelledGeometry(clamp_count=2, clamp_start_side=1))
    half = _clamp_boxes(UnmodelledGeometry(clamp_count=2, clamp_start_side=1, clamp_at_1=0.25))
    assert np.allclose(half[1][0], drawn[1][0]) and not np.allclose(half[0][0], drawn[0][0])


def _top_points(term, rng, fraction=(0.0, 1.0)) -> np.ndarray:
    """Points on the tops of the term's clamps (a part of each top along its side: ``fraction``)."""
    pts = []
    for lo, hi in _clamp_boxes(term):
        u = rng.random((300, 2))
        p = np.column_stack([lo[0] + u[:, 0] * (hi[0] - lo[0]), lo[1] + u[:, 1] * (hi[1] - lo[1]),
                             np.full(300, hi[2])])
        pts.append(p)
    return np.concatenate(pts)


def test_layout_is_measured_from_points_off_the_part():
    truth = UnmodelledGeometry(clamp_count=3, clamp_height_mm=18, clamp_start_side=3, clamp_at_1=0.3,
                               clamp_at_2=0.6, clamp_at_3=0.8)
    rng = np.random.default_rng(0)
    pts = _top_points(truth, rng)
    table = np.column_stack([rng.uniform(-100, 100, 2000), rng.uniform(-100, 100, 2000), np.full(2000, -0.01)])
    defaults = make_term({"type": "unmodelled_geometry"}).params
    sides = measure_sides(np.concatenate([pts, table]), LO, HI, defaults)
    assert sorted(sides) == [0, 1, 3]  # -y, +x, +y: the table's points are not a clamp
    for side, at in ((3, 0.3), (0, 0.6), (1, 0.8)):
        assert sides[side][0] == pytest.approx(at, abs=0.03)
        assert sides[side][1] == pytest.approx(18.0, abs=0.1)
    found = layouts(sides)
    assert found[0]["clamp_count"] == 3 and found[0]["clamp_start_side"] == 3
    assert all(set(sides) <= {(int(f["clamp_start_side"]) + k) % 4 for k in range(int(f["clamp_count"]))}
               for f in found)
    # the smallest layout reproduces the clamps it was measured from
    boxes = _clamp_boxes(make_term({"type": "unmodelled_geometry", **found[0]}))
    for (lo, hi), (tlo, thi) in zip(boxes, _clamp_boxes(truth)):
        assert np.abs(lo - tlo).max() < 1.5 and np.abs(hi - thi).max() < 1.5


def test_layouts_fill_unmeasured_sides_of_the_chain():
    # clamps seen on +x and -x only: the term's consecutive sides need a third clamp between them
    found = layouts({0: (0.5, 20.0), 2: (0.4, 20.0)})
    assert {int(f["clamp_count"]) for f in found} == {3, 4}
    three = [f for f in found if f["clamp_count"] == 3]
    assert sorted(int(f["clamp_start_side"]) for f in three) == [0, 2]
    assert all(sum(v is None for k, v in f.items() if k.startswith("clamp_at")) == 1 for f in three)
    assert layouts({}) == []


def test_fitted_layout_reports_only_the_clamps_it_has():
    from vpp.diagnosis.explain import FIT_SPECS

    spec = FIT_SPECS["unmodelled_geometry"]
    one = spec.report((1.0, 16.7, 2.0, 0.26, 0.0, 0.0, 0.0, 4.0))
    assert one == {"clamp_count": 1, "clamp_height_mm": 16.7, "clamp_start_side": 2, "clamp_at_1": 0.26,
                   "table_material": 4}
    assert set(spec.report((3.0, 16.7, 2.0, 0.26, 0.5, 0.7, 0.0, 0.0))) >= {"clamp_at_2", "clamp_at_3"}


@pytest.mark.parametrize("table_points, material", [(60, 4), (3000, 0)])
def test_a_table_that_returns_many_points_is_a_bright_one(table_points, material):
    """The layouts' table: the default anodised-black one where few off-part points lie on the
    table's plane, matte white (preset 0) where many do; the clamps are matched with the other
    points either way."""
    from types import SimpleNamespace

    from scenes import box_mesh, looking_down, make_part
    from vpp.diagnosis.explain import FIT_SPECS
    from vpp.diagnosis.fixtures import layout_candidates
    from vpp.simulation.scanner import Scanner

    truth = UnmodelledGeometry(clamp_count=2, clamp_height_mm=18, clamp_start_side=0, clamp_at_1=0.5, clamp_at_2=0.5)
    rng = np.random.default_rng(1)
    clamps = _top_points(truth, rng)
    table = np.column_stack([rng.uniform(-90, 90, table_points), rng.uniform(-60, 60, table_points),
                             np.full(table_points, -0.01)])
    pts = np.concatenate([clamps, table])
    sim = SimpleNamespace(recorded=[SimpleNamespace(points=pts, off_part=np.ones(len(pts), bool))],
                          part=make_part([box_mesh(LO, HI)]), configs=[looking_down(240.0)], scanner=Scanner.preset())
    spec = FIT_SPECS["unmodelled_geometry"]
    found = layout_candidates(sim, spec)
    assert found and all(spec.report(v)["table_material"] == material for v in found)
    assert spec.report(found[0])["clamp_count"] == 2
