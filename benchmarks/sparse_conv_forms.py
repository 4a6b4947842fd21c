"""Three forms of the sparse convolutions on a real view, timed in the same run.

    python benchmarks/sparse_conv_forms.py [--part cylinder] [--edge-length 0.5] [--view 40] [--repeat 3]
                                           [--threads 1]

The shipped 3DSCP-Net runs on the learned features of one candidate view of the planner (the
cylinder at ε_l = 0.5 mm, its four exposures as feature sets on shared sites). Its submanifold
convolutions run in two forms:

- *gather–GEMM–scatter* (:class:`vpp.coverage.sparse.SubmanifoldConv3d`, what vpp uses): per kernel
  offset, gather the input rows that have a neighbour there, one GEMM, scatter-add into the outputs;
  on the CPU a weight of fewer than 16 output channels is zero-padded to 16 columns for its GEMMs
  (:data:`vpp.coverage.sparse.CPU_MIN_COLUMNS`; every convolution, strided ones too);
- the same *unpadded* (``CPU_MIN_COLUMNS = 0``, vpp's form until session 28);
- *im2col*: a (sites × 27) neighbour table, one gather of every site's 27 neighbours (a zero row
  where there is none) into (sites, 27 · C_in), one GEMM with the (27 · C_in, C_out) weight, in
  chunks of ≤ 4 M gathered values.

All give the same network output (checked here). ``--threads``: torch's threads (1: what each of
the planner's two workers has on this 2-core machine). Writes ``benchmarks/results/sparse_conv_forms.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from predict_speed import planner_views  # benchmarks/ is on the path of a script run from it

from vpp.coverage.features import features_exposures
from vpp.coverage.sparse import SparseTensor, SubmanifoldConv3d, submanifold_map
from vpp.coverage.train import GROUPS
from vpp.coverage.voxels import voxelize
from vpp.simulation.config import ScanConfig

ROOT = Path(__file__).resolve().parents[1]


def neighbour_table(x: SparseTensor, k: int) -> torch.Tensor:
    """(M, k³) input row of each site's neighbour at each offset, M where there is none; cached."""
    key = ("nbr", x.stride, k)
    if key not in x.cache:
        pairs = submanifold_map(x, k)
        m = len(x.coords)
        table = torch.full((m, len(pairs)), m, dtype=torch.long)
        for o, p in enumerate(pairs):
            if p is None:
                table[:, o] = torch.arange(m)
            else:
                table[p[1], o] = p[0]
        x.cache[key] = table
    return x.cache[key]


def im2col_forward(self: SubmanifoldConv3d, x: SparseTensor) -> SparseTensor:
    """The im2col form of :meth:`SubmanifoldConv3d.forward` (no bias: the network has none)."""
    f = x.feats
    table = neighbour_table(x, self.k)
    padded = torch.cat([f, f.new_zeros((1,) + f.shape[1:])])
    w = self.weight.reshape(-1, self.cout)                       # (k³ · C_in, C_out), offset-major
    out = f.new_empty(f.shape[:-1] + (self.cout,))
    step = max(1, (1 << 22) // (table.shape[1] * int(np.prod(f.shape[1:]))))
    for s in range(0, len(f), step):
        g = padded[table[s:s + step]]                            # (n, k³, [E,] C_in)
        if f.ndim == 3:
            g = g.permute(0, 2, 1, 3)                            # (n, E, k³, C_in)
        out[s:s + step] = g.reshape(g.shape[:-2] + (-1,)) @ w
    return x.replace(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="cylinder")
    ap.add_argument("--edge-length", type=float, default=0.5)
    ap.add_argument("--view", type=int, default=40, help="index of the candidate view")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/sparse_conv_forms.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    part, scanner, ck, views = planner_views(args.part, args.edge_length)
    members = views[args.view]
    cfg = ScanConfig(members[0].T_part_scanner, members[0].exposure_us)
    fs = features_exposures(part, scanner, cfg, [c.exposure_us for c in members])
    e, f = len(fs), fs[0].values.shape[1]
    v = voxelize(fs[0].values[:, :3], np.concatenate([x.values for x in fs], axis=1), None,
                 ck.meta.get("voxel_size", 0.28))
    means = v.features.reshape(len(v.coords), e, f)
    group = GROUPS[ck.meta.get("group", 5)]
    feats = np.stack([ck.normalizer.transform(means[:, k])[:, group] for k in range(e)], 1)
    coords = torch.cat([torch.zeros((len(v.coords), 1), dtype=torch.long), torch.as_tensor(v.coords)], 1)

    def run():
        with torch.no_grad():
            return ck.model(SparseTensor(coords, torch.as_tensor(feats, dtype=torch.float32)))

    def timed():
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            out = run()
            best = min(best, time.perf_counter() - t0)
        return out, best

    import vpp.coverage.sparse as sparse

    ref, t_gather = timed()
    width = sparse.CPU_MIN_COLUMNS
    sparse.CPU_MIN_COLUMNS = 0
    try:
        unpadded, t_unpadded = timed()
    finally:
        sparse.CPU_MIN_COLUMNS = width
    original = SubmanifoldConv3d.forward
    SubmanifoldConv3d.forward = im2col_forward
    try:
        new, t_im2col = timed()
    finally:
        SubmanifoldConv3d.forward = original
    res = {"part": args.part, "triangles": int(part.n_triangles), "voxels": int(len(v.coords)), "exposures": e,
           "torch_threads": torch.get_num_threads(), "seconds_gather_gemm_scatter": t_gather,
           "seconds_unpadded": t_unpadded, "unpadded_over_padded": t_unpadded / t_gather,
           "seconds_im2col": t_im2col, "im2col_over_gather": t_im2col / t_gather,
           "max_output_difference_unpadded": float((unpadded - ref).abs().max()),
           "max_output_difference": float((new - ref).abs().max())}
    print(json.dumps(res, indent=2))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
