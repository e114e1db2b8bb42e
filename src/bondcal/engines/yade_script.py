"""Uniaxial compression of one bonded granule in Yade — the script bondcal's Yade engine runs.

Run by :mod:`bondcal.engines.yade` as ``yade -x -n -j 1 yade_script.py INPUT.json OUTPUT.json``;
it is not imported by bondcal (Yade's names exist only inside Yade). Everything it needs is in
INPUT.json, already in SI units and already mapped to Yade's quantities by the engine (see the
mapping in :mod:`bondcal.engines.yade`). It writes OUTPUT.json with the recorded platen forces.

The test: fraction spheres (CohFrictMat) bonded where their contact spheres overlap, two platens
(FrictMat) below and above, bottom fixed, top moving down at the loading speed. Platens are
spheres of radius ``platen_radius_m`` (1 m), flat on the granule's scale: Yade's Hertz-Mindlin
takes the effective radius ``R1 R2 / (R1 + R2)`` of the two bodies, which for a wall or a box is
``r / 2`` instead of the plane's ``r``; a 1 m sphere gives ``r (1 - r / 1 m)``.
"""

import json
import math
import sys
import time


def _scene(cfg):
    """Materials, spheres and engines; returns the handles the later phases change."""
    # Yade's classes are injected into the script's globals by `yade`; import them explicitly.
    from yade import O, utils
    from yade.wrapper import (
        Bo1_Sphere_Aabb,
        CohFrictMat,
        ForceResetter,
        FrictMat,
        Ig2_Sphere_Sphere_ScGeom6D,
        InsertionSortCollider,
        InteractionLoop,
        Ip2_CohFrictMat_CohFrictMat_CohFrictPhys,
        Ip2_FrictMat_FrictMat_MindlinPhys,
        Law2_ScGeom6D_CohFrictPhys_CohesionMoment,
        Law2_ScGeom_MindlinPhys_Mindlin,
        MatchMaker,
        NewtonIntegrator,
    )

    p, w, b = cfg["particle"], cfg["platen"], cfg["bond"]
    pmat = O.materials.append(CohFrictMat(
        young=p["young_Pa"], poisson=p["poisson_ratio"], density=p["density_kg_m3"],
        frictionAngle=math.atan(p["friction"]), isCohesive=b["enabled"], momentRotationLaw=True,
        # formation-step strengths: unbreakable until each bond gets its own values below
        fragile=True, normalCohesion=1e30, shearCohesion=1e30, label="particle"))
    wmat = O.materials.append(FrictMat(
        young=w["young_Pa"], poisson=w["poisson_ratio"], density=w["density_kg_m3"],
        frictionAngle=math.atan(w["friction"]), label="platen"))

    ids = O.bodies.append([utils.sphere((x, y, z), r, material=pmat) for x, y, z, r in cfg["spheres"]])
    ratio = b["contact_radius_ratio"] if b["enabled"] else 1.0
    bo1 = Bo1_Sphere_Aabb(aabbEnlargeFactor=ratio)
    ig2 = Ig2_Sphere_Sphere_ScGeom6D(interactionDetectionFactor=ratio)
    ip2_coh = Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=b["enabled"], setCohesionOnNewContacts=False)
    ip2_hm = Ip2_FrictMat_FrictMat_MindlinPhys(
        betan=MatchMaker(algo="val", val=w["damping_ratio"]), betas=MatchMaker(algo="val", val=w["damping_ratio"]),
        frictAngle=MatchMaker(algo="val", val=math.atan(w["friction"])))
    law_coh = Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=True, always_use_moment_law=False)
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([bo1]),
        InteractionLoop([ig2], [ip2_coh, ip2_hm], [law_coh, Law2_ScGeom_MindlinPhys_Mindlin()]),
        NewtonIntegrator(damping=cfg.get("global_damping", 0.0), gravity=(0, 0, 0)),
    ]
    return {"pmat": pmat, "wmat": wmat, "ids": ids, "bo1": bo1, "ig2": ig2, "ip2_coh": ip2_coh}


def _form_bonds(b, scene):
    """One step with enlarged detection, then the parallel-bond values per bond; returns their count.

    The formation step runs with a vanishing time step: Yade's cohesive law measures the normal
    force from unp = 0 (not from the pair's gap at bonding), which would kick the particles;
    with dt ~ 0 nothing moves, then each bond gets unp = its gap (stress-free, as a parallel
    bond at formation) and the parallel-bond stiffnesses and strengths.
    """
    from yade import O
    from yade.wrapper import CohFrictPhys

    O.dt = 1e-30
    O.step()
    scene["bo1"].aabbEnlargeFactor = 1.0
    scene["ig2"].interactionDetectionFactor = 1.0
    scene["ip2_coh"].setCohesionNow = False
    n_bonds = 0
    for i in O.interactions:
        ph = i.phys
        if isinstance(ph, CohFrictPhys) and ph.normalAdhesion > 0:
            n_bonds += 1
            ph.unp = i.geom.penetrationDepth
            ph.kn, ph.ks = b["kn_N_m"], b["ks_N_m"]
            ph.kr, ph.ktw = b["kr_Nm_rad"], b["ktw_Nm_rad"]
            ph.normalAdhesion, ph.shearAdhesion = b["normal_adhesion_N"], b["shear_adhesion_N"]
            ph.cohesionDisablesFriction = True
            ph.fragile = True
            ph.shearForce = (0, 0, 0)
    for body in O.bodies:
        body.state.vel = (0, 0, 0)
        body.state.angVel = (0, 0, 0)
    pmat_obj = O.materials[scene["pmat"]]
    pmat_obj.normalCohesion, pmat_obj.shearCohesion = b["normal_strength_Pa"], b["shear_strength_Pa"]
    return n_bonds


def _platens(cfg, wmat):
    """Huge fixed spheres tangent to the granule (added after bonding); returns (bottom, top, top z0)."""
    from yade import O, utils

    ld = cfg["loading"]
    R = cfg["platen_radius_m"]
    bot = O.bodies.append(utils.sphere((0, 0, cfg["z_min_m"] - R), R, material=wmat, fixed=True))
    top_z0 = cfg["z_max_m"] + ld["initial_gap_m"] + R
    top = O.bodies.append(utils.sphere((0, 0, top_z0), R, material=wmat, fixed=True))
    O.bodies[top].state.vel = (0, 0, -ld["platen_speed_m_s"])
    return bot, top, top_z0


def _drive(ld, bot, top, top_z0, max_wall, t_wall):
    """Move the top platen and record every ``record_every`` steps until a stop rule fires.

    A PyRunner inside Yade's loop records and stops (one O.run call: each call costs ms).
    Returns the record (lists per column) and the stop reason.
    """
    from yade import O, utils
    from yade.wrapper import PyRunner

    k = int(ld["record_every"])
    drop, contact_N = ld["drop_fraction"], ld["contact_threshold_N"]
    rec = {"time_s": [], "travel_m": [], "force_top_N": [], "force_bottom_N": [], "kinetic_energy_J": []}
    state = {"contact_at": None, "peak": 0.0, "crushed_at": None, "stopped": "max_travel"}

    def record():
        x = top_z0 - O.bodies[top].state.pos[2]
        ft = O.forces.f(top)[2]
        fb = -O.forces.f(bot)[2]
        rec["time_s"].append(O.time)
        rec["travel_m"].append(x)
        rec["force_top_N"].append(ft)
        rec["force_bottom_N"].append(fb)
        rec["kinetic_energy_J"].append(utils.kineticEnergy())
        if state["contact_at"] is None and ft >= contact_N:
            state["contact_at"] = x
        if state["contact_at"] is not None:
            state["peak"] = max(state["peak"], ft)
            if state["crushed_at"] is None and ft < (1.0 - drop) * state["peak"]:
                state["crushed_at"] = x
        limit = (state["contact_at"] if state["contact_at"] is not None else ld["initial_gap_m"]) + ld["max_travel_m"]
        stop = None
        if state["crushed_at"] is not None and x >= state["crushed_at"] + ld["stop_travel_after_crush_m"]:
            stop = "crushed"
        elif x > limit:
            stop = "max_travel"
        elif time.time() - t_wall > max_wall:
            stop = "max_wall_s"
        elif not (math.isfinite(ft) and math.isfinite(fb)):
            stop = "unstable"
        if stop:
            state["stopped"] = stop
            O.pause()

    globals()["_bondcal_record"] = record  # PyRunner commands run in the script's globals
    O.engines = O.engines + [PyRunner(command="_bondcal_record()", iterPeriod=k, initRun=False)]
    # Steps needed to reach the travel limit, with margin; the recorder pauses earlier.
    n_max = int(1.2 * (ld["initial_gap_m"] + 2 * ld["max_travel_m"]) / (ld["platen_speed_m_s"] * O.dt)) + 10 * k
    O.run(n_max, True)
    return rec, state["stopped"]


def _intact_bonds():
    """Bonds (cohesive contacts) still unbroken."""
    from yade import O
    from yade.wrapper import CohFrictPhys

    return sum(1 for i in O.interactions
               if isinstance(i.phys, CohFrictPhys) and i.phys.normalAdhesion > 0 and not i.phys.cohesionBroken)


def main(inp_path, out_path):
    """Read INPUT.json, build, bond, load and record; write OUTPUT.json."""
    from yade import O

    cfg = json.load(open(inp_path))
    t_wall = time.time()
    scene = _scene(cfg)
    n_bonds = _form_bonds(cfg["bond"], scene) if cfg["bond"]["enabled"] else 0
    O.dt = cfg["loading"]["dt_s"]
    bot, top, top_z0 = _platens(cfg, scene["wmat"])
    rec, stopped = _drive(cfg["loading"], bot, top, top_z0, cfg.get("max_wall_s", 1e9), t_wall)
    out = {
        **rec, "n_particles": len(scene["ids"]), "n_bonds_formed": n_bonds,
        "n_bonds_broken": n_bonds - _intact_bonds(), "steps": int(O.iter), "simulated_time_s": O.time,
        "dt_s": O.dt, "stopped": stopped, "yade_wall_s": time.time() - t_wall,
    }
    with open(out_path, "w") as fh:
        json.dump(out, fh)


if __name__ == "__main__" and len(sys.argv) >= 3:
    main(sys.argv[1], sys.argv[2])
