#!/usr/bin/env python3
"""MuJoCo baseline for `tinydt bench sim`: the same URDF, servos and floor as
`tests/mujoco/crosscheck.py` builds, trotting open loop with dt-sim's `Trot` gait (by default
period 0.5 s, shoulder swing 0.3 rad, knee lift 0.4 rad about the balance pose) at 50 Hz control, on
one thread, timed in MuJoCo's own C loop (`mj_step` with `nstep`, position actuators with
the servo's Kp, Kd and torque limit: no Python per physics step).

    python3 benches/sim_mujoco.py --urdf assets/bittle.urdf --seconds 3 \
        --servo '{"stiffness": 1.2, "damping": 0.03, "max_torque": 0.29, "max_speed": 4.2,
                  "joint_damping": 0.001, "armature": 2e-6}'

(`tinydt bench sim --mujoco python3` runs it with the servo and the trot it simulates,
`--trot '{"period": ..., "shoulder_amplitude": ..., "knee_lift": ...}'`.)

Prints one JSON object: physics_steps_per_sec (the median of 3 runs), the time step, the
simulated seconds per wall second, and MuJoCo's version. Needs `pip install mujoco`.
"""
import argparse
import json
import math
import os
import statistics
import sys
import time

import mujoco
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "mujoco"))
import crosscheck  # noqa: E402  (the robot as the cross-check builds it)

BALANCE = math.pi / 6
CONTROL_DT = 0.02


def trot(t, gait):
    """dt-sim's open-loop `Trot` (crates/sim/src/policy.rs) at time t, with the parameters
    `tinydt bench sim` passes (`period`, `shoulder_amplitude`, `knee_lift`)."""
    a = np.full(8, BALANCE)
    for leg, phase in enumerate([0.0, 0.5, 0.0, 0.5]):
        p = 2 * math.pi * (t / gait["period"] + phase)
        a[leg] += gait["shoulder_amplitude"] * math.sin(p)
        a[leg + 4] -= gait["knee_lift"] * max(-math.cos(p), 0.0)
    return a


def native_servos(model, servo):
    """MuJoCo's own position servos: Kp and Kd (implicit), clamped to the torque limit."""
    for i in range(model.nu):
        model.actuator_gainprm[i, 0] = servo["stiffness"]
        model.actuator_biasprm[i, 1:3] = [-servo["stiffness"], -servo["damping"]]
        model.actuator_forcelimited[i] = 1
        model.actuator_forcerange[i] = [-servo["max_torque"], servo["max_torque"]]


def run(model, qadr, gait, seconds):
    data = mujoco.MjData(model)
    data.qpos[2] = 0.0875
    data.qpos[3] = 1.0
    data.qpos[qadr] = BALANCE
    per_control = round(CONTROL_DT / model.opt.timestep)
    t, steps = 0.0, 0
    for _ in range(200):  # warm-up, as tinydt bench sim
        data.ctrl[:] = trot(t, gait)
        mujoco.mj_step(model, data, nstep=per_control)
        t += CONTROL_DT
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        data.ctrl[:] = trot(t, gait)
        mujoco.mj_step(model, data, nstep=per_control)
        t += CONTROL_DT
        steps += per_control
    return steps / (time.perf_counter() - start)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--urdf", required=True)
    ap.add_argument("--servo", required=True, help="dt-sim's ServoConfig as JSON")
    ap.add_argument("--trot", default='{"period": 0.5, "shoulder_amplitude": 0.3, "knee_lift": 0.4}',
                    help="dt-sim's Trot as JSON (tinydt bench sim passes its own)")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--dt", type=float, default=0.001, help="MuJoCo's time step (s)")
    ap.add_argument("--friction", type=float, default=0.8)
    args = ap.parse_args()
    with open(args.urdf) as f:
        urdf = f.read()
    servo = json.loads(args.servo)
    model, qadr, _ = crosscheck.build_robot(urdf, servo, args.friction, 9.81)
    model.opt.timestep = args.dt
    native_servos(model, servo)
    gait = json.loads(args.trot)
    runs = [run(model, qadr, gait, args.seconds) for _ in range(3)]
    rate = statistics.median(runs)
    print(json.dumps({
        "physics_steps_per_sec": rate,
        "runs": runs,
        "dt": args.dt,
        "real_time_factor": rate * args.dt,
        "mujoco": mujoco.__version__,
    }))


if __name__ == "__main__":
    main()
