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

    ``part``: a :class:`vpp.simulation.part.Part` or a path, read as ``vpp plan`` reads it (STEP
    meshed at ``edge_length``, by default 0.5 mm or coarser where that gives more than
    ``max_triangles``, default 1 000 000; or a mesh, used as given, or subdivided to
    ``edge_length`` where that is given); ``roi``: a
    :class:`vpp.planning.roi.Roi`, a roi.json path or the roi.json content as a dict;
    ``scanner``: a :class:`vpp.simulation.scanner.Scanner`, a scanner.json path or None (the
    preset). ``robot``: as ``vpp plan``, by default the UR5e cell with the part at its default
    place (:class:`vpp.planning.reach.Robot`; the plan's poses then carry joint angles); a
    :class:`~vpp.planning.reach.Robot` of your own, or None (or False) for no reachability check
    (``vpp plan --no-robot``). ``terms``: a terms.json path, or a list of physics terms (dicts
    as in terms.json, or terms made by :func:`vpp.simulation.terms.make_term`); ``exposures``
    (µs) and ``cap_views``: the candidates' exposures and sphere-cap views, as ``vpp plan
    --exposures`` and ``--cap-views``. Other options go to :func:`vpp.planning.plan.plan`
    (``coverage``, ``max_poses``, ``refine``, ``seed``, ...), checked as the command checks its
    flags (``ValueError`` or ``TypeError`` naming the option); ``setups=N`` (N ≥ 2) plans up to N setups of the
    part (:func:`vpp.planning.setups.plan_setups`, ``vpp plan --setups``). The files given as
    paths are recorded by their hashes in the plan's ``inputs``, as the command does. Returns a
    :class:`vpp.planning.plan.Plan`; its ``save(path)`` writes plan.json (and with several setups
    ``setup_plans`` holds each setup's own plan), and its ``write(out_dir)`` what ``vpp plan
    --out`` writes: plan.json, report.html and its pictures.
    """
    from pathlib import Path

    from vpp.errors import RoiError
    from vpp.planning.plan import check_options, file_hash
    from vpp.planning.plan import plan as _plan
    from vpp.planning.reach import Robot, default_placement
    from vpp.planning.roi import Roi, load_roi, parse_roi
    from vpp.simulation.part import Part, load_part
    from vpp.simulation.scanner import Scanner

    # the options first, as the command checks its flags: a wrong one is refused before any work
    check_options(options)
    # the command's --exposures and --cap-views, as keywords
    candidate_options = dict(options.pop("candidate_options", None) or {})
    if options.get("exposures") is not None:
        candidate_options["exposures_us"] = tuple(sorted({float(e) for e in options.pop("exposures")}))
    options.pop("exposures", None)
    if options.get("cap_views") is not None:
        candidate_options["n_cap"] = int(options.pop("cap_views"))
    options.pop("cap_views", None)
    if candidate_options:
        options["candidate_options"] = candidate_options
    inputs = {}
    terms = options.get("terms")
    if isinstance(terms, (str, Path)):                # a terms.json, as --terms
        from vpp.simulation.terms import TERMS, _load_builtin, load_terms

        _load_builtin()
        if not Path(terms).exists() and str(terms) in TERMS:
            raise TypeError(f"terms: {str(terms)!r} is the name of a term; give [{{'type': {str(terms)!r}}}] "
                            "or a terms.json path")

        inputs["terms"] = file_hash(terms)
        options["terms"] = load_terms(terms)
    elif terms is not None:
        from vpp.simulation.terms import make_term

        try:
            options["terms"] = [make_term(t) if isinstance(t, dict) else t for t in terms]
        except TypeError:
            raise TypeError(f"terms: expected a terms.json path or a list of physics terms, got {terms!r}") from None
        bad = [t for t in options["terms"] if not hasattr(t, "scene")]
        if bad:
            raise TypeError(f"terms: expected a terms.json path or a list of physics terms (dicts as in "
                            f"terms.json, or vpp.simulation.terms.make_term's), got {bad[0]!r}")
    if not isinstance(part, (Part, str, Path)):
        raise TypeError(f"part: expected a vpp Part or the path of a STEP or mesh file, got {type(part).__name__}")
    if not isinstance(part, Part):
        inputs["part"] = file_hash(part)
        # meshed as `vpp plan` meshes it (ε_l 0.5 mm within the triangle budget unless given; a
        # mesh is subdivided only when it is given)
        edge = options.pop("edge_length", None)
        part = load_part(part, edge_length=edge, max_triangles=options.pop("max_triangles", None),
                         subdivide_to=edge, progress=options.get("progress"),
                         sharp_angle_deg=options.pop("sharp_angle_deg", 30.0))
    if isinstance(roi, (str, Path)):
        inputs["roi"] = file_hash(roi)
        roi = load_roi(roi, part)
    elif isinstance(roi, dict):
        import hashlib
        import json

        # the content's hash, as a file's would be recorded
        inputs["roi"] = "sha256:" + hashlib.sha256(json.dumps(roi, sort_keys=True).encode()).hexdigest()
        roi = parse_roi(roi, part)
    elif not isinstance(roi, Roi):
        raise RoiError(f"roi: expected a Roi, a roi.json path or its content as a dict, got {type(roi).__name__}")
    if not isinstance(scanner, Scanner):
        if scanner is not None:
            inputs["scanner"] = file_hash(scanner)
        scanner = Scanner.load(scanner)
    robot = options.pop("robot", "default")
    if isinstance(robot, str) and robot == "default":
        robot = Robot(part_in_base=default_placement(part.vertices))      # as `vpp plan` places it
    elif robot is False:
        robot = None
    elif robot is not None and not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a vpp.planning.reach.Robot, None or False, got {type(robot).__name__}")
    if options.get("coverage") == "learned" and options.get("predictor") is None:
        from vpp.coverage.predict import load_predictor

        model = options.pop("model", None)
        if model is not None:
            from vpp.coverage.predict import model_file

            inputs["model"] = file_hash(model_file(model))
        options["predictor"] = load_predictor(model)
    # the keys `vpp plan` writes, null where not given
    options["inputs"] = {**dict.fromkeys(("part", "roi", "scanner", "model", "terms")), **inputs,
                         **(options.get("inputs") or {})}
    setups = int(options.pop("setups", 1))
    if setups > 1 and robot is None:
        raise ValueError("setups > 1 needs the robot cell (the part is placed on the table in it): "
                         "leave robot out, or give a Robot")
    if setups > 1:
        from vpp.planning.setups import plan_setups

        result = plan_setups(part, roi, scanner, robot=robot, max_setups=setups, **options)
    else:
        result = _plan(part, roi, scanner, robot=robot, **options)
    # what Plan.write needs to write the command's outputs (report.html and its pictures)
    result.context.update(part=part, scanner=scanner, roi_mask=roi.mask(part))
    return result


def check(part, recordings, roi=None, scanner=None, plan=None, progress=None):
    """What executed scans acquired of a part's specifications (the library form of ``vpp check``).

    ``part``: a :class:`vpp.simulation.part.Part` or a path (a STEP meshed at 0.5 mm, or coarser
    within 1 000 000 triangles; a mesh as given); ``recordings``: a recording folder or a folder of
    them (DESIGN: config.json and points.ply each), or a list of
    :class:`vpp.simulation.recording.Recording`; ``roi``: as :func:`plan` takes it, or None (every
    face reported, nothing to meet); ``scanner``: as :func:`plan`; ``plan``: the plan the
    recordings executed (a :class:`vpp.planning.plan.Plan`, a plan.json path or its content), its
    predictions set beside what was acquired. Returns a :class:`vpp.planning.check.Check`
    (``first_time_right``, ``short_faces``, per-spec and per-face shares; ``to_dict()`` is
    check.json).
    """
    from pathlib import Path

    from vpp.errors import ConfigError
    from vpp.planning.check import check_recordings
    from vpp.planning.roi import Roi, load_roi, parse_roi
    from vpp.simulation.jsonio import load_json
    from vpp.simulation.part import Part, load_part
    from vpp.simulation.recording import load_recordings
    from vpp.simulation.scanner import Scanner

    if not isinstance(part, (Part, str, Path)):
        raise TypeError(f"part: expected a vpp Part or the path of a STEP or mesh file, got {type(part).__name__}")
    if not isinstance(part, Part):
        part = load_part(part, edge_length=None, progress=progress)     # as vpp plan meshes it
    if isinstance(recordings, (str, Path)):
        recordings = load_recordings(recordings)
    if isinstance(roi, (str, Path)):
        roi = load_roi(roi, part)
    elif isinstance(roi, dict):
        roi = parse_roi(roi, part)
    elif roi is not None and not isinstance(roi, Roi):
        raise TypeError(f"roi: expected a Roi, a roi.json path, its content as a dict or None, got {type(roi).__name__}")
    if not isinstance(scanner, Scanner):
        scanner = Scanner.load(scanner)
    if isinstance(plan, (str, Path)):
        plan = load_json(plan, ConfigError)
    elif plan is not None and hasattr(plan, "to_dict"):
        plan = plan.to_dict()
    return check_recordings(part, scanner, list(recordings), roi, plan, progress=progress)
