"""vpp: plan structured-light scans of machined parts and predict what the scanner will acquire.

Subpackages (imports run one way: simulation <- coverage <- planning/diagnosis <- cli):

- :mod:`vpp.simulation`: the virtual scanner (scanner model, parts and meshing, Embree scenes,
  materials, fringe patterns, rendering, decoding, triangulation).
- :mod:`vpp.coverage`: theoretical visibility, features, labels, voxels, 3DSCP-Net.
- :mod:`vpp.planning`: GPS specifications, candidate poses, set cover, refinement, plans.
- :mod:`vpp.diagnosis`: the mismatch diagnosis between simulation and recordings.
"""

__version__ = "0.1.0"


def plan(part, roi, scanner=None, **options):
    """Plan the scans of a part's GPS specifications (the library form of ``vpp plan``).

    ``part``: a :class:`vpp.simulation.part.Part` or a path (STEP meshed at ``edge_length``,
    default 1 mm, coarser where that gives more than ``max_triangles``, default 1 000 000; or a
    mesh); ``roi``: a :class:`vpp.planning.roi.Roi` or a roi.json path;
    ``scanner``: a :class:`vpp.simulation.scanner.Scanner`, a scanner.json path or None (the
    preset). Other options go to :func:`vpp.planning.plan.plan` (``coverage``, ``max_poses``,
    ``robot``, ``refine``, ``seed``, ...); ``setups=N`` (N ≥ 2) plans up to N setups of the part
    (:func:`vpp.planning.setups.plan_setups`, ``vpp plan --setups``). Returns a
    :class:`vpp.planning.plan.Plan`; its ``save(path)`` writes plan.json (and with several setups
    ``setup_plans`` holds each setup's own plan).
    """
    from pathlib import Path

    from vpp.planning.plan import plan as _plan
    from vpp.planning.roi import load_roi
    from vpp.simulation.part import MAX_TRIANGLES, Part, load_part
    from vpp.simulation.scanner import Scanner

    if not isinstance(part, Part):
        part = load_part(part, edge_length=options.pop("edge_length", 1.0),
                         max_triangles=options.pop("max_triangles", MAX_TRIANGLES))
    if isinstance(roi, (str, Path)):
        roi = load_roi(roi, part)
    if not isinstance(scanner, Scanner):
        scanner = Scanner.load(scanner)
    if options.get("coverage") == "learned" and options.get("predictor") is None:
        from vpp.coverage.predict import load_predictor

        options["predictor"] = load_predictor(options.pop("model", None))
    setups = int(options.pop("setups", 1))
    if setups > 1:
        from vpp.planning.setups import plan_setups

        return plan_setups(part, roi, scanner, max_setups=setups, **options)
    return _plan(part, roi, scanner, **options)
