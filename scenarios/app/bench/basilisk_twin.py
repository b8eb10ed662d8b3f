"""A Basilisk twin of ``lis-to-tracking``, for timing the two simulators side by side.

``citlalli bench run --vs-basilisk`` runs this module in a child interpreter (Basilisk bundles
its own MuJoCo, which cannot share a process with ours): ``python -m
citlalli.scenarios.app.bench.basilisk_twin PARAMS.json REPEATS`` prints, as JSON, each
run's wall time of ``SimBaseClass.ExecuteSimulation`` and the simulated time. The
parameters come from our scenario (:func:`twin_parameters`), so both fly the same spacecraft:

* the bus's inertia about its centre of mass (wheels' transverse inertia and mass included)
  and mass, a 500 km circular orbit (point-mass Earth);
* the four pyramid wheels (spin axes, rotor inertia, torque and speed limits, Coulomb
  friction) as Basilisk ``BalancedWheels``;
* an IMU (``imuSensor`` with its gyro noise from our gyro's ARW at its 125 Hz, read through
  ``imuComm``) in a 125 Hz task;
* a star-tracker noise model (``starTracker``, ``stComm``) at 5 Hz, with our vector tracker's
  per-frame sigmas;
* an attitude filter: ``inertialUKF`` on the star tracker (its gyro buffer message stays
  empty: no Basilisk module fills an ``AccDataMsg`` from ``imuSensor``, so the filter
  propagates with its rigid-body-and-wheels model);
* MRP feedback (``inertial3D``, ``attTrackingError`` on the filter's estimate, ``mrpFeedback``
  with our controller's natural frequency and damping, ``rwMotorTorque`` onto the four
  wheels) at 10 Hz; the target steps at 60 s to the scenario's slew target (Basilisk's MRP
  feedback has no eigenaxis rate profile);
* the 0.1 s dynamics step (RK4) over the scenario's 240 s.

What differs is said where the figures are shown (docs/closed-loop.md): citlalli's loop also
flies a gyro-driven MEKF with delayed tracker outputs and replays, a rate-limited slew
profile and the environment's disturbance torques.
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np


def twin_parameters(scenario_name: str = "lis-to-tracking") -> dict:
    """The Basilisk twin's parameters from a citlalli scenario (SI units, body axes)."""
    from citlalli.rotations import quat_to_matrix
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides
    from citlalli.startracker.camera import q_ic_from_pointing

    sc = with_overrides(load_scenario(scenario_name), images=False)
    r = Runner(sc)
    w = r.world
    m, d = w.model, w.data
    R_ib = quat_to_matrix(w.q_ib)
    # The whole spacecraft's inertia about its centre of mass, in body axes, less each wheel's
    # spin inertia about its axis (Basilisk adds the wheels' Js itself).
    masses = m.body_mass[1:]
    com = (masses[:, None] * d.xipos[1:]).sum(axis=0) / masses.sum()
    inertia = np.zeros((3, 3))
    for b in range(1, m.nbody):
        R = d.ximat[b].reshape(3, 3)
        I_b = R @ np.diag(m.body_inertia[b]) @ R.T
        rr = d.xipos[b] - com
        inertia += I_b + m.body_mass[b] * (rr @ rr * np.eye(3) - np.outer(rr, rr))
    inertia = R_ib.T @ inertia @ R_ib
    wc = sc.spacecraft.wheel
    wheels = []
    for j in w.wheels.dof_ids:
        jnt = int(np.flatnonzero(m.jnt_dofadr == j)[0])
        axis_b = R_ib.T @ d.xaxis[jnt]
        inertia -= wc.inertia_kg_m2 * np.outer(axis_b, axis_b)
        wheels.append(
            {
                "axis_b": axis_b.tolist(),
                "js_kg_m2": wc.inertia_kg_m2,
                "u_max_n_m": wc.max_torque_n_m,
                "omega_max_rpm": wc.max_speed_rpm,
                "coulomb_n_m": wc.coulomb_n_m,
            }
        )
    g = sc.gyro
    arw = math.radians(g.arw_deg_per_rt_h) / 60.0  # rad / sqrt(s)
    slew = next(e for e in sc.timeline if e.mode == "slew")
    R_bc = r.mount.R_bc
    q_target = q_ic_from_pointing(slew.target.ra_deg, slew.target.dec_deg, slew.target.roll_deg)
    q_target_ib = r.mount.q_ib(q_target)
    ctl = sc.controller
    i_max = float(np.max(np.linalg.eigvalsh(inertia)))
    return {
        "mass_kg": float(masses.sum()),
        "inertia_b": inertia.tolist(),
        "wheels": wheels,
        "altitude_m": sc.orbit.altitude_km * 1e3 if sc.orbit else 500e3,
        "q_ib0": [float(x) for x in w.q_ib],
        "w_b0": [float(x) for x in w.w_b],
        "q_target_ib": [float(x) for x in q_target_ib],
        "t_slew_s": float(slew.t_s),
        "duration_s": float(sc.duration_s),
        "dt_s": float(sc.spacecraft.timestep_s),
        "imu_hz": float(g.rate_hz),
        "gyro_sigma_rad_s": arw * math.sqrt(g.rate_hz),
        "st_hz": float(sc.star_tracker.rate_hz),
        "st_sigma_rad": [math.radians(2.0 / 3600.0)] * 2 + [math.radians(10.0 / 3600.0)],
        "dcm_cb": R_bc.T.tolist(),
        "ctl_hz": float(ctl.rate_hz),
        # MRP feedback L = -K sigma - P omega: sigma ~ theta / 4 for small angles, so
        # K = 4 I wn^2 and P = 2 zeta wn I (the largest principal inertia).
        "K": 4.0 * i_max * ctl.natural_frequency_rad_s**2,
        "P": 2.0 * ctl.damping_ratio * ctl.natural_frequency_rad_s * i_max,
    }


def _mrp(q) -> list:
    """MRP of the Hamilton scalar-first ``q`` (the shorter rotation)."""
    q = np.asarray(q, float)
    if q[0] < 0:
        q = -q
    return (q[1:] / (1.0 + q[0])).tolist()


def run_twin(p: dict) -> tuple[float, float, float]:
    """Build and run the twin once; returns the wall time of ExecuteSimulation (s), the
    simulated time (s) and the final pointing error against the target (deg, from the true
    attitude: a check that the twin flies)."""
    from Basilisk.architecture import messaging
    from Basilisk.fswAlgorithms import (
        attTrackingError,
        imuComm,
        inertial3D,
        inertialUKF,
        mrpFeedback,
        rwMotorTorque,
        stComm,
    )
    from Basilisk.simulation import imuSensor, reactionWheelStateEffector, spacecraft, starTracker
    from Basilisk.utilities import (
        SimulationBaseClass,
        macros,
        orbitalMotion,
        simIncludeGravBody,
        simIncludeRW,
        unitTestSupport,
    )

    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("twin")
    for name, dt in (
        ("dyn", p["dt_s"]),
        ("imu", 1.0 / p["imu_hz"]),
        ("st", 1.0 / p["st_hz"]),
        ("fsw", 1.0 / p["ctl_hz"]),
    ):
        proc.addTask(sim.CreateNewTask(name, macros.sec2nano(dt)))

    sc = spacecraft.Spacecraft()
    sc.ModelTag = "cubesat"
    sc.hub.mHub = p["mass_kg"]
    sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
    sc.hub.IHubPntBc_B = unitTestSupport.np2EigenMatrix3d(np.ravel(p["inertia_b"]).tolist())
    sim.AddModelToTask("dyn", sc, 1)
    grav = simIncludeGravBody.gravBodyFactory()
    earth = grav.createEarth()
    earth.isCentralBody = True
    grav.addBodiesTo(sc)

    rws = simIncludeRW.rwFactory()
    for wh in p["wheels"]:
        rws.create(
            "custom",
            wh["axis_b"],
            Js=wh["js_kg_m2"],
            u_max=wh["u_max_n_m"],
            Omega_max=wh["omega_max_rpm"],
            fCoulomb=wh["coulomb_n_m"],
            useRWfriction=True,
            Omega=0.0,
            RWModel=messaging.BalancedWheels,
        )
    rw = reactionWheelStateEffector.ReactionWheelStateEffector()
    rw.ModelTag = "wheels"
    rws.addToSpacecraft(sc.ModelTag, rw, sc)
    sim.AddModelToTask("dyn", rw, 2)

    oe = orbitalMotion.ClassicElements()
    oe.a = earth.radEquator + p["altitude_m"]
    oe.e, oe.i, oe.Omega, oe.omega, oe.f = 0.0, math.radians(97.4), 0.0, 0.0, 0.0
    r_n, v_n = orbitalMotion.elem2rv(earth.mu, oe)
    sc.hub.r_CN_NInit = r_n
    sc.hub.v_CN_NInit = v_n
    # Basilisk's sigma_BN maps N to B: the inverse of our q_ib.
    q_bi = np.asarray(p["q_ib0"]) * [1, -1, -1, -1]
    sc.hub.sigma_BNInit = [[x] for x in _mrp(q_bi)]
    sc.hub.omega_BN_BInit = [[x] for x in p["w_b0"]]

    imu = imuSensor.ImuSensor()
    imu.ModelTag = "imu"
    s = p["gyro_sigma_rad_s"]
    imu.PMatrixGyro = np.diag([s, s, s]).tolist()
    imu.setErrorBoundsGyro([1e3, 1e3, 1e3])
    imu.scStateInMsg.subscribeTo(sc.scStateOutMsg)
    sim.AddModelToTask("imu", imu)
    imu_comm = imuComm.imuComm()
    imu_comm.dcm_BP = np.eye(3).ravel().tolist()
    imu_comm.imuComInMsg.subscribeTo(imu.sensorOutMsg)
    sim.AddModelToTask("imu", imu_comm)

    st = starTracker.StarTracker()
    st.ModelTag = "star_tracker"
    st.PMatrix = np.diag(p["st_sigma_rad"]).tolist()
    st.walkBounds = [1.0, 1.0, 1.0]
    st.dcm_CB = p["dcm_cb"]
    st.scStateInMsg.subscribeTo(sc.scStateOutMsg)
    sim.AddModelToTask("st", st)
    st_comm = stComm.stComm()
    st_comm.dcm_BP = np.asarray(p["dcm_cb"]).T.ravel().tolist()
    st_comm.stSensorInMsg.subscribeTo(st.sensorOutMsg)
    sim.AddModelToTask("st", st_comm)

    inertia = np.ravel(p["inertia_b"]).tolist()
    vc = messaging.VehicleConfigMsgPayload()
    vc.ISCPntB_B = inertia
    vc_msg = messaging.VehicleConfigMsg().write(vc)
    rw_params = rws.getConfigMessage()

    ukf = inertialUKF.inertialUKF()
    ukf.ModelTag = "ukf"
    ukf.alpha, ukf.beta, ukf.kappa, ukf.switchMag = 0.02, 2.0, 0.0, 1.2
    ukf.stateInit = _mrp(q_bi) + list(p["w_b0"])
    ukf.covarInit = (np.eye(6) * 1e-4).ravel().tolist()
    qn = np.eye(6)
    qn[:3, :3] *= 1e-8
    qn[3:, 3:] *= 1e-8
    ukf.qNoise = qn.ravel().tolist()
    st_data = inertialUKF.STMessage()
    st_data.noise = (np.diag(np.square(p["st_sigma_rad"]))).ravel().tolist()
    ukf.STDatasStruct.STMessages = [st_data]
    ukf.STDatasStruct.numST = 1
    ukf.STDatasStruct.STMessages[0].stInMsg.subscribeTo(st_comm.stAttOutMsg)
    gyro_buffer = messaging.AccDataMsg().write(messaging.AccDataMsgPayload())
    ukf.gyrBuffInMsg.subscribeTo(gyro_buffer)
    ukf.massPropsInMsg.subscribeTo(vc_msg)
    ukf.rwParamsInMsg.subscribeTo(rw_params)
    ukf.rwSpeedsInMsg.subscribeTo(rw.rwSpeedOutMsg)
    sim.AddModelToTask("fsw", ukf, 10)  # first in its task: the others read its estimate

    guid = inertial3D.inertial3D()
    guid.ModelTag = "inertial3D"
    guid.sigma_R0N = _mrp(q_bi)
    sim.AddModelToTask("fsw", guid, 9)
    err = attTrackingError.attTrackingError()
    err.ModelTag = "attError"
    err.attNavInMsg.subscribeTo(ukf.navStateOutMsg)
    err.attRefInMsg.subscribeTo(guid.attRefOutMsg)
    sim.AddModelToTask("fsw", err, 8)
    ctl = mrpFeedback.mrpFeedback()
    ctl.ModelTag = "mrpFeedback"
    ctl.K, ctl.P, ctl.Ki = p["K"], p["P"], -1.0
    ctl.guidInMsg.subscribeTo(err.attGuidOutMsg)
    ctl.vehConfigInMsg.subscribeTo(vc_msg)
    ctl.rwParamsInMsg.subscribeTo(rw_params)
    ctl.rwSpeedsInMsg.subscribeTo(rw.rwSpeedOutMsg)
    sim.AddModelToTask("fsw", ctl, 7)
    alloc = rwMotorTorque.rwMotorTorque()
    alloc.ModelTag = "rwMotorTorque"
    alloc.controlAxes_B = [1, 0, 0, 0, 1, 0, 0, 0, 1]
    alloc.rwParamsInMsg.subscribeTo(rw_params)
    alloc.vehControlInMsg.subscribeTo(ctl.cmdTorqueOutMsg)
    sim.AddModelToTask("fsw", alloc, 6)
    rw.rwMotorCmdInMsg.subscribeTo(alloc.rwMotorTorqueOutMsg)

    sim.InitializeSimulation()
    wall = 0.0
    target = np.asarray(p["q_target_ib"]) * [1, -1, -1, -1]
    for t_stop, sigma in ((p["t_slew_s"], None), (p["duration_s"], _mrp(target))):
        if sigma is not None:
            guid.sigma_R0N = sigma
        sim.ConfigureStopTime(macros.sec2nano(t_stop))
        t0 = time.perf_counter()
        sim.ExecuteSimulation()
        wall += time.perf_counter() - t0
    sigma_bn = np.asarray(sc.scStateOutMsg.read().sigma_BN)
    q_true_bi = np.concatenate([[1.0 - sigma_bn @ sigma_bn], 2.0 * sigma_bn]) / (
        1.0 + sigma_bn @ sigma_bn
    )
    cos_half = abs(float(q_true_bi @ target))
    pointing_deg = math.degrees(2.0 * math.acos(min(cos_half, 1.0)))
    return wall, sim.TotalSim.CurrentNanos * 1e-9, pointing_deg


def main(argv: list[str]) -> int:
    with open(argv[0]) as f:
        params = json.load(f)
    runs = [run_twin(params) for _ in range(int(argv[1]))]
    print(json.dumps(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
