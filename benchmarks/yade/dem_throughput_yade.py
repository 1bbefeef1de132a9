# Yade side of benchmarks/dem_throughput.py --vs-yade; run as
#   yade -j1 -n -x benchmarks/yade/dem_throughput_yade.py SCENE.json RESULT.json
# SCENE.json (written by dem_throughput.py): packing file (x y z r rows, m), walls (x-, x+, y-,
# y+, z-, z+), contact law, damping, dt, steps. The same scene as ours: CohFrictMat spheres with
# rolling resistance (incremental form, elastic), frictionless walls without rolling, local damping,
# servo walls at p0 (TriaxialStressController), fixed dt, single thread. Yade is only a benchmark
# reference here, never a dependency of the product.
import json
import math
import sys
import time

from yade import O, utils
from yade.wrapper import (Bo1_Box_Aabb, Bo1_Sphere_Aabb, CohFrictMat, ForceResetter, Ig2_Box_Sphere_ScGeom6D,
                          Ig2_Sphere_Sphere_ScGeom6D, InsertionSortCollider, InteractionLoop,
                          Ip2_CohFrictMat_CohFrictMat_CohFrictPhys, Law2_ScGeom6D_CohFrictPhys_CohesionMoment,
                          NewtonIntegrator, TriaxialStressController)

scene_file, result_file = sys.argv[1], sys.argv[2]
with open(scene_file) as f:
    scene = json.load(f)
law = scene["law"]

grains = O.materials.append(CohFrictMat(
    young=law["young"], poisson=law["stiffness_ratio"], frictionAngle=math.radians(law["friction_deg"]),
    density=law["density"], isCohesive=False, momentRotationLaw=True, alphaKr=law["rolling_beta"],
    alphaKtw=0.0, etaRoll=-1.0, etaTwist=-1.0, normalCohesion=0.0, shearCohesion=0.0, label="grains"))
walls_mat = O.materials.append(CohFrictMat(
    young=law["wall_young"], poisson=law["stiffness_ratio"], frictionAngle=0.0, density=0.0, isCohesive=False,
    momentRotationLaw=False, label="walls"))

w = scene["walls"]
lo, hi = (w[0], w[2], w[4]), (w[1], w[3], w[5])
thickness = 0.1 * min(hi[a] - lo[a] for a in range(3))
walls = utils.aabbWalls([lo, hi], thickness=thickness, oversizeFactor=1.5, material=walls_mat)
wall_ids = O.bodies.append(walls)
spheres = []
with open(scene["packing"]) as f:
    for line in f:
        if line.startswith("#") or not line.strip():
            continue
        x, y, z, r = map(float, line.split())
        spheres.append(utils.sphere((x, y, z), r, material=grains))
O.bodies.append(spheres)

p0 = scene["p0"]
triax = TriaxialStressController(
    wall_left_id=wall_ids[0], wall_right_id=wall_ids[1], wall_bottom_id=wall_ids[2], wall_top_id=wall_ids[3],
    wall_back_id=wall_ids[4], wall_front_id=wall_ids[5], thickness=thickness, stressMask=7,
    goal1=-p0, goal2=-p0, goal3=-p0, internalCompaction=False, max_vel=scene["max_wall_velocity"])
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Box_Aabb()]),
    InteractionLoop([Ig2_Sphere_Sphere_ScGeom6D(), Ig2_Box_Sphere_ScGeom6D()],
                    [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys()],
                    [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=True, always_use_moment_law=True)]),
    triax,
    NewtonIntegrator(damping=scene["damping"]),
]
O.dt = scene["dt"]

O.run(scene["warmup_steps"], True)
n = len(spheres)
t0 = time.perf_counter()
c0 = time.process_time()
O.run(scene["steps"], True)
elapsed = time.perf_counter() - t0
cpu = time.process_time() - c0
contacts = sum(1 for i in O.interactions if i.isReal and i.id1 >= len(wall_ids) and i.id2 >= len(wall_ids))
result = dict(n=n, steps=scene["steps"], seconds=elapsed, particle_steps_per_s=n * scene["steps"] / elapsed,
              cpu_seconds=cpu, particle_steps_per_cpu_s=n * scene["steps"] / cpu,
              contacts_per_particle=2.0 * contacts / n, mean_stress=triax.meanStress, threads=O.numThreads)
with open(result_file, "w") as f:
    json.dump(result, f)
print(json.dumps(result))
