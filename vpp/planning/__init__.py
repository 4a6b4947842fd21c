"""The view planner: ROI, candidates, reachability, coverage matrix, set cover, refinement, report."""

#: Camera resolution of the simulated coverage model (a fraction of the scanner's pixels): the
#: default of :func:`vpp.planning.plan.plan` and of ``vpp plan --scale``.
SIMULATED_SCALE = 0.2
