"""A new user's flange (session 27): a disc of 80 mm with a boss of 40 mm, a bore of 20 mm, four
bolt holes on a 60 mm circle and a keyway slot in the rim; written as part.step here.

    python benchmarks/parts/flange/make_part.py   (run from that folder)
"""
import gmsh, math
gmsh.initialize(); gmsh.option.setNumber("General.Terminal", 0)
gmsh.model.add("flange")
occ = gmsh.model.occ
disc = occ.addCylinder(0, 0, 0, 0, 0, 12, 40)
boss = occ.addCylinder(0, 0, 12, 0, 0, 15, 20)
body, _ = occ.fuse([(3, disc)], [(3, boss)])
bore = occ.addCylinder(0, 0, -1, 0, 0, 30, 10)
holes = [(3, occ.addCylinder(30 * math.cos(a), 30 * math.sin(a), -1, 0, 0, 14, 3)) for a in [k * math.pi / 2 + math.pi / 4 for k in range(4)]]
slot = occ.addBox(-40, -4, 8, 12, 8, 5)   # a keyway slot cut into the disc's rim top
cut, _ = occ.cut(body, [(3, bore)] + holes + [(3, slot)])
occ.synchronize()
gmsh.write("part.step")
gmsh.finalize()
