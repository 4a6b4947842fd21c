import gmsh, sys
gmsh.initialize(); gmsh.option.setNumber("General.Terminal", 0)
# Part A: stepped block with a concave corner and a cylinder boss
gmsh.model.add("stepboss")
occ = gmsh.model.occ
b1 = occ.addBox(-30, -20, 0, 60, 40, 10)      # base
b2 = occ.addBox(-30, -20, 10, 25, 40, 15)     # tall step on -x side -> concave corner at x=-5,z=10
c = occ.addCylinder(15, 0, 10, 0, 0, 12, 7)  # boss on the low side
out, _ = occ.fuse([(3, b1)], [(3, b2), (3, c)])
occ.synchronize()
gmsh.write("stepboss.step")
gmsh.finalize()
gmsh.initialize(); gmsh.option.setNumber("General.Terminal", 0)
gmsh.model.add("other")
occ = gmsh.model.occ
occ.addBox(-25, -25, 0, 50, 50, 15)
occ.synchronize()
gmsh.write("plainblock.step")
gmsh.finalize()
