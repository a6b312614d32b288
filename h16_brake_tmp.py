import numpy as np
from sim.bench.tracking import scenario_dict
from sim.config import parse_scenario
from sim.world.build import build_world
from sim.world.physics import Simulation
for v0, wcmd in ((1.0, 0.0), (1.5, 0.0), (0.5, 1.9)):
    sc = parse_scenario(scenario_dict(1.0))
    world = build_world(sc, "repeat"); sim, veh = Simulation(world), world.vehicle
    veh.set_command(v0, 0.0); sim.step(2500)
    x0 = veh.pose2d(); v_start = veh.velocity()[0]
    veh.set_command(0.0, wcmd); t0 = sim.time
    vs=[]
    while sim.time - t0 < 3.0:
        sim.step(5); vs.append(veh.velocity()[0])
        if abs(vs[-1]) < 0.01 and wcmd == 0: break
    x1 = veh.pose2d()
    d = np.hypot(x1[0]-x0[0], x1[1]-x0[1])
    print(f"from v={v_start:.2f} cmd (0,{wcmd}): travelled {d:.3f} m in {sim.time-t0:.2f} s; implied decel {v_start**2/2/max(d,1e-6):.2f} m/s^2; v after 0.3s {vs[min(29,len(vs)-1)]:.2f} n={len(vs)}")
