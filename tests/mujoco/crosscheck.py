#!/usr/bin/env python3
"""Checks dt-sim against MuJoCo: replays tinydt episode files open loop in MuJoCo, and runs
the known-answer physics cases that dt-sim's tests run.

    python3 tests/mujoco/crosscheck.py replay runs/x/demos/episode-000000.mcap [...]
    python3 tests/mujoco/crosscheck.py cases

`replay` reads each episode's URDF, the physics and servo settings it ran with and its floor
friction (all stored in the file), builds the same robot in MuJoCo (a free base, the URDF's
masses, inertias and collision shapes, robot geoms colliding only with the floor, dt-sim's
servo law with the same Kp, Kd, torque limit, speed limit, joint damping and armature, 0.1 ms
steps, the episode's dynamic friction coefficient), applies the episode's joint targets at its control rate, and prints one JSON object
per episode with both engines' forward displacement, speed, heading drift, mean body height,
foot slip during stance and falls. dt-sim's side is read from the file's own `/tf` records.

`cases` runs the known-answer cases (a box sliding down a slope, a box resting on a slope, a
servo step response, a foot pressed into the floor, a dropped body) in MuJoCo and prints each
with its analytic answer; `cargo test -p dt-sim --test known_answers` runs them in dt-sim.

Needs `pip install mujoco mcap numpy`.
"""
import argparse
import json
import math
import re
import sys

import mujoco
import numpy as np
from mcap.reader import make_reader

JOINTS = [
    "lf_shoulder_joint", "rf_shoulder_joint", "rb_shoulder_joint", "lb_shoulder_joint",
    "lf_knee_joint", "rf_knee_joint", "rb_knee_joint", "lb_knee_joint",
]
FEET = ["lf_shank", "rf_shank", "rb_shank", "lb_shank"]
TOE = np.array([0.0484, 0.0, 0.0])  # toe sphere centre in the shank frame (bittle.urdf)
TOE_RADIUS = 0.005
# A toe counts as in stance when its lowest point is within this of the floor (m).
STANCE_GAP = 0.0005
# The environment's fall test (dt-sim TerminationConfig defaults).
MAX_TILT = 1.0
MIN_HEIGHT = 0.04
MUJOCO_DT = 0.0001
# dt-sim's two servo presets (crates/sim/src/servo.rs), for the servo step case; `replay` reads
# the servo from each episode file instead.
SERVO_PRESETS = {
    "paper": {"stiffness": 5.25, "damping": 0.25, "max_torque": 5.0, "max_speed": None,
              "joint_damping": 0.001, "armature": 2e-6},
    "realistic": {"stiffness": 1.2, "damping": 0.03, "max_torque": 0.29, "max_speed": 4.2,
                  "joint_damping": 0.001, "armature": 2e-6},
}


# ---------------------------------------------------------------- reading an episode


def read_episode(path):
    """The URDF, the attached run config, the metadata, and per control step the base pose,
    every frame transform and the joint targets. A file that cannot be read ends the run
    with one line naming it."""
    try:
        return _read_episode(path)
    except (OSError, ValueError, KeyError) as e:
        sys.exit(f"error: {path}: {e}")
    except Exception as e:  # mcap's own errors (bad magic, truncated records)
        sys.exit(f"error: {path}: not a readable MCAP episode ({type(e).__name__}: {e})")


def _read_episode(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        urdf = config = meta = None
        for a in reader.iter_attachments():
            if a.name == "robot.urdf":
                urdf = a.data.decode()
            elif a.name == "config.json":
                config = json.loads(a.data)
        f.seek(0)
        reader = make_reader(f)
        for m in reader.iter_metadata():
            if m.name == "episode":
                meta = m.metadata
        f.seek(0)
        reader = make_reader(f)
        frames, targets = [], []
        for _, channel, message in reader.iter_messages(topics=["/tf", "/bittle/joints"]):
            data = json.loads(message.data)
            if channel.topic == "/tf":
                frames.append({t["child_frame_id"]: t for t in data["transforms"]})
            else:
                targets.append([data["target"][j] for j in JOINTS])
    if urdf is None or config is None or meta is None:
        raise ValueError("not a tinydt episode (no robot.urdf, config.json or episode metadata)")
    sim = config.get("sim")
    if sim is None:
        raise ValueError("its config.json has no `sim` settings (written before tinydt stored "
                         "them): collect it again")
    return urdf, sim, meta, frames, np.array(targets)


def quat_to_matrix(q):
    """Rotation matrix of a quaternion given as (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def frame_pose(frames, name):
    """World pose (rotation, translation) of frame `name` from one step's transforms."""
    t = frames[name]
    r = quat_to_matrix([t["rotation"][k] for k in "xyzw"])
    p = np.array([t["translation"][k] for k in "xyz"])
    parent = t["parent_frame_id"]
    if parent == "world":
        return r, p
    pr, pp = frame_pose(frames, parent)
    return pr @ r, pp + pr @ p


def dtsim_track(frames):
    """Base positions, base rotations and toe positions per logged step, from `/tf`."""
    base_p, base_r, toes = [], [], []
    for f in frames:
        r, p = frame_pose(f, "base_link")
        base_p.append(p)
        base_r.append(r)
        row = []
        for foot in FEET:
            fr, fp = frame_pose(f, foot)
            row.append(fp + fr @ TOE)
        toes.append(row)
    return np.array(base_p), np.array(base_r), np.array(toes)


# ---------------------------------------------------------------- the MuJoCo robot


def with_free_base(urdf):
    """The URDF with a `world` link and a floating joint to its root, which MuJoCo's URDF
    reader turns into a free joint (it would weld the root to the world otherwise)."""
    root = root_link(urdf)
    urdf = re.sub(r"<collision\s+name=\"[^\"]*\"", "<collision", urdf)  # names repeat per leg
    robot_end = urdf.index(">", urdf.index("<robot")) + 1
    return (urdf[:robot_end] + '\n  <link name="world"/>\n'
            f'  <joint name="floating_base" type="floating"><parent link="world"/>'
            f'<child link="{root}"/></joint>\n' + urdf[robot_end:])


def root_link(urdf):
    import xml.etree.ElementTree as ET
    tree = ET.fromstring(urdf)
    links = [l.get("name") for l in tree.findall("link")]
    children = {j.find("child").get("link") for j in tree.findall("joint")}
    return next(l for l in links if l not in children)


def build_robot(urdf, servo, friction, gravity):
    """A MuJoCo model of the URDF on a floor, with dt-sim's servos, and its joint and
    actuator indices in OpenCat order."""
    spec = mujoco.MjSpec.from_string(with_free_base(urdf))
    spec.option.timestep = MUJOCO_DT
    spec.option.gravity = [0, 0, -gravity]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.compiler.discardvisual = True
    for g in spec.geoms:
        # Robot geoms touch the floor and nothing else (dt-sim turns self-contacts off).
        g.contype, g.conaffinity = 2, 0
        g.friction = [friction, 0.005, 0.0001]
        g.mass = 0.0
        g.density = 0.0
    floor = spec.worldbody.add_geom()
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [100, 100, 0.1]
    floor.contype, floor.conaffinity = 0, 2
    floor.friction = [friction, 0.005, 0.0001]
    for name in JOINTS:
        j = spec.joint(name)
        j.damping = [servo["joint_damping"], 0.0, 0.0]
        j.armature = servo["armature"]
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        a = spec.add_actuator()
        a.name = name
        a.target = name
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        # A general actuator whose gains `Servos` switches between PD and torque limit.
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    model = spec.compile()
    qpos = [model.jnt_qposadr[model.joint(n).id] for n in JOINTS]
    feet = [model.body(n).id for n in FEET]
    return model, np.array(qpos), feet


class Servos:
    """dt-sim's servo law (crates/sim/src/servo.rs, physics.rs), set on MuJoCo's actuators
    before every step: the PD torque Kp (q* - q) - Kd q' while the torque it predicts for the
    step is within the limit, else the limit torque less Kd q' (a DC motor's torque-speed
    line). Kd is MuJoCo's affine velocity bias, integrated implicitly as dt-sim does."""

    def __init__(self, model, qadr, servo):
        self.model, self.servo = model, servo
        self.qadr = qadr
        self.dadr = np.array([model.jnt_dofadr[model.actuator_trnid[i, 0]]
                              for i in range(model.nu)])
        model.actuator_biasprm[:, 2] = -servo["damping"]

    def apply(self, data, set_point):
        s, m = self.servo, self.model
        q, qd = data.qpos[self.qadr], data.qvel[self.dadr]
        wanted = s["stiffness"] * (set_point - (q + MUJOCO_DT * qd)) - s["damping"] * qd
        free = np.abs(wanted) <= s["max_torque"]
        m.actuator_gainprm[:, 0] = np.where(free, s["stiffness"], 1.0)
        m.actuator_biasprm[:, 1] = np.where(free, -s["stiffness"], 0.0)
        data.ctrl[:] = np.where(free, set_point, np.copysign(s["max_torque"], wanted))


def slew(current, commanded, max_speed, dt):
    if max_speed is None:
        return commanded
    step = max_speed * dt
    return current + np.clip(commanded - current, -step, step)


def mujoco_replay(urdf, sim, meta, frames, targets, friction="dynamic"):
    servo = sim["servo"]
    physics = sim["physics"]
    control_dt = physics["dt"] * physics["substeps"]
    mu = float(meta[f"{friction}_friction"])
    model, qadr, feet = build_robot(urdf, servo, mu, physics["gravity"])
    data = mujoco.MjData(model)
    base = frames[0]["base_link"]
    data.qpos[0:3] = [base["translation"][k] for k in "xyz"]
    data.qpos[3:7] = [base["rotation"][k] for k in "wxyz"]
    q0 = np.array(sim["initial_pose"])
    data.qpos[qadr] = q0
    mujoco.mj_forward(model, data)
    per_control = round(control_dt / MUJOCO_DT)
    set_point = q0.copy()
    servos = Servos(model, qadr, servo)
    base_p, base_r, toes = [], [], []
    for k in range(len(targets)):
        base_p.append(data.xpos[1].copy())
        base_r.append(data.xmat[1].reshape(3, 3).copy())
        toes.append([data.xpos[b] + data.xmat[b].reshape(3, 3) @ TOE for b in feet])
        for _ in range(per_control):
            set_point = slew(set_point, targets[k], servo["max_speed"], MUJOCO_DT)
            servos.apply(data, set_point)
            mujoco.mj_step(model, data)
    return np.array(base_p), np.array(base_r), np.array(toes)


# ---------------------------------------------------------------- the measures


def yaw(r):
    return math.atan2(r[1, 0], r[0, 0])


def summarize(base_p, base_r, toes, control_dt):
    heading = yaw(base_r[0])
    forward = np.array([math.cos(heading), math.sin(heading), 0.0])
    steps = len(base_p)
    tilt = np.arccos(np.clip(base_r[:, 2, 2], -1, 1))
    fallen = np.nonzero((tilt > MAX_TILT) | (base_p[:, 2] < MIN_HEIGHT))[0]
    end = int(fallen[0]) if len(fallen) else steps - 1
    seconds = max(end, 1) * control_dt
    displacement = float((base_p[end] - base_p[0]) @ forward)
    # In stance: the toe's lowest point within STANCE_GAP of the floor (or into it) at both
    # ends of a control step.
    down = toes[:, :, 2] - TOE_RADIUS < STANCE_GAP
    stance = down[:-1] & down[1:]
    moved = np.linalg.norm(toes[1:, :, :2] - toes[:-1, :, :2], axis=2) / control_dt
    slip = float(moved[stance].mean()) if stance.any() else 0.0
    drift = (yaw(base_r[end]) - heading + math.pi) % (2 * math.pi) - math.pi
    # Speed along the body's own heading, step by step: what the gait does, whatever turns
    # it made (displacement along the initial heading shrinks as the robot turns).
    headings = np.array([[math.cos(yaw(r)), math.sin(yaw(r))] for r in base_r[:end]])
    steps_xy = base_p[1 : end + 1, :2] - base_p[:end, :2]
    walked = float(np.sum(steps_xy * headings)) / seconds if end else 0.0
    return {
        "forward_displacement_m": round(displacement, 4),
        "forward_speed_m_s": round(displacement / seconds, 4),
        "speed_along_heading_m_s": round(walked, 4),
        "heading_drift_deg": round(math.degrees(drift), 2),
        "mean_body_height_m": round(float(base_p[: end + 1, 2].mean()), 4),
        "stance_foot_slip_m_s": round(slip, 4),
        "stance_fraction": round(float(stance.mean()), 3),
        "fell": bool(len(fallen)),
        "fell_at_s": round(end * control_dt, 2) if len(fallen) else None,
    }


def replay(path, friction):
    urdf, sim, meta, frames, targets = read_episode(path)
    control_dt = sim["physics"]["dt"] * sim["physics"]["substeps"]
    ours = summarize(*dtsim_track(frames), control_dt)
    theirs = summarize(*mujoco_replay(urdf, sim, meta, frames, targets, friction), control_dt)
    def ratio(key):
        if abs(theirs[key]) < 1e-4:
            return None
        return round(ours[key] / theirs[key], 3)
    return {
        "episode": path,
        "gait": meta["gait"],
        "servo": sim["servo"],
        "seconds": round(len(targets) * control_dt, 2),
        "mujoco_dt": MUJOCO_DT,
        "mujoco_friction": float(meta[f"{friction}_friction"]),
        "dt_sim": ours,
        "mujoco": theirs,
        "speed_ratio_dt_sim_to_mujoco": ratio("forward_speed_m_s"),
        "heading_speed_ratio_dt_sim_to_mujoco": ratio("speed_along_heading_m_s"),
        "same_direction": ours["forward_displacement_m"] * theirs["forward_displacement_m"] > 0,
    }


# ---------------------------------------------------------------- known-answer cases


def box_world(slope, friction, size=0.02, mass=0.1, gravity=9.81):
    """A box on a floor tilted by `slope` (the gravity vector is tilted instead)."""
    spec = mujoco.MjSpec()
    spec.option.timestep = MUJOCO_DT
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.gravity = [gravity * math.sin(slope), 0, -gravity * math.cos(slope)]
    floor = spec.worldbody.add_geom()
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [100, 100, 0.1]
    floor.friction = [friction, 0.005, 0.0001]
    body = spec.worldbody.add_body()
    body.pos = [0, 0, size]
    body.add_freejoint()
    g = body.add_geom()
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.size = [size, size, size]
    g.mass = mass
    g.friction = [friction, 0.005, 0.0001]
    return spec.compile()


def case_slide(slope, friction, seconds=1.0):
    model = box_world(slope, friction)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    settle = round(0.1 / MUJOCO_DT)
    for _ in range(settle):
        mujoco.mj_step(model, data)
    x0, v0 = data.qpos[0], data.qvel[0]
    n = round(seconds / MUJOCO_DT)
    for _ in range(n):
        mujoco.mj_step(model, data)
    t = n * MUJOCO_DT
    # x = x0 + v0 t + a t²/2 → a
    return 2 * (data.qpos[0] - x0 - v0 * t) / t ** 2, data.qpos[0] - x0


def case_drop(height=0.05, seconds=0.5):
    model = box_world(0.0, 1.0)
    data = mujoco.MjData(model)
    data.qpos[2] = height + 0.02
    top = 0.0
    landed = False
    for _ in range(round(seconds / MUJOCO_DT)):
        mujoco.mj_step(model, data)
        if data.ncon:
            landed = True
        if landed:
            top = max(top, data.qpos[2] - 0.02)
    return {"rebound_above_rest_m": round(float(top), 5),
            "rest_height_error_m": round(float(data.qpos[2] - 0.02), 5)}


def servo_reference(servo, inertia, target, times, h=1e-7):
    """The servo law as one ODE, integrated finely (RK4): J q'' = tau(q, q') - b q'."""
    kp, kd, tmax, b = (servo[k] for k in ("stiffness", "damping", "max_torque", "joint_damping"))
    j = inertia + servo["armature"]

    def accel(q, v):
        wanted = kp * (target - q) - kd * v
        tau = wanted if abs(wanted) <= tmax else math.copysign(tmax, wanted) - kd * v
        return (tau - b * v) / j

    q = v = t = 0.0
    out = []
    for at in times:
        while t < at - 1e-12:
            k1q, k1v = v, accel(q, v)
            k2q, k2v = v + 0.5 * h * k1v, accel(q + 0.5 * h * k1q, v + 0.5 * h * k1v)
            k3q, k3v = v + 0.5 * h * k2v, accel(q + 0.5 * h * k2q, v + 0.5 * h * k2v)
            k4q, k4v = v + h * k3v, accel(q + h * k3q, v + h * k3v)
            q += h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            t += h
        out.append(q)
    return out


def case_servo_step(servo, target=1.0):
    """A 42 mm, 16 g shank on one knee servo (no gravity, no contact) stepped by `target`:
    the largest error (rad) against the reference over 0.3 s, in MuJoCo with dt-sim's law."""
    spec = mujoco.MjSpec()
    spec.option.timestep = MUJOCO_DT
    spec.option.gravity = [0, 0, 0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    body = spec.worldbody.add_body()
    body.name = "shank"
    body.mass = 0.016
    body.ipos = [0.019, 0, 0]
    body.inertia = [2.1867e-07, 2.4853e-06, 2.4373e-06]
    j = body.add_joint()
    j.name = "knee"
    j.axis = [0, 1, 0]
    j.damping = [servo["joint_damping"], 0.0, 0.0]
    j.armature = servo["armature"]
    a = spec.add_actuator()
    a.target = "knee"
    a.trntype = mujoco.mjtTrn.mjTRN_JOINT
    a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    model = spec.compile()
    data = mujoco.MjData(model)
    servos = Servos(model, np.array([0]), servo)
    n = round(0.3 / MUJOCO_DT)
    times = [(k + 1) * MUJOCO_DT for k in range(n)]
    want = servo_reference(servo, 2.4853e-6 + 0.016 * 0.019 ** 2, target, times[::10])
    worst = 0.0
    for k in range(n):
        servos.apply(data, np.array([target]))
        mujoco.mj_step(model, data)
        if k % 10 == 0:
            worst = max(worst, abs(data.qpos[0] - want[k // 10]))
    return worst


def case_toe(radius=0.005, mass=0.07, g=9.81):
    """A toe-sized ball with a quarter of the robot on it: how far it sinks at rest, pressed
    with four times its weight, and how high it springs after the press."""
    spec = mujoco.MjSpec()
    spec.option.timestep = MUJOCO_DT
    floor = spec.worldbody.add_geom()
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [1, 1, 0.1]
    body = spec.worldbody.add_body()
    body.pos = [0, 0, radius]
    body.add_freejoint()
    ball = body.add_geom()
    ball.type = mujoco.mjtGeom.mjGEOM_SPHERE
    ball.size = [radius, 0, 0]
    ball.mass = mass
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(round(0.2 / MUJOCO_DT)):
        mujoco.mj_step(model, data)
    resting = radius - data.qpos[2]
    data.xfrc_applied[1, 2] = -4 * mass * g
    for _ in range(round(0.2 / MUJOCO_DT)):
        mujoco.mj_step(model, data)
    pressed = radius - data.qpos[2]
    data.xfrc_applied[1, 2] = 0
    top = -1.0
    for _ in range(round(0.3 / MUJOCO_DT)):
        mujoco.mj_step(model, data)
        top = max(top, data.qpos[2] - radius)
    return {"resting_sink_m": round(float(resting), 6), "pressed_sink_m": round(float(pressed), 6),
            "rebound_above_rest_m": round(float(top), 6)}


def cases():
    g = 9.81
    out = []
    for deg, mu in [(30.0, 0.3), (20.0, 0.1)]:
        th = math.radians(deg)
        a, _ = case_slide(th, mu)
        want = g * (math.sin(th) - mu * math.cos(th))
        out.append({"case": f"box slides down a {deg:g} deg slope, mu {mu}",
                    "analytic_m_s2": round(want, 4), "mujoco_m_s2": round(float(a), 4)})
    th = math.radians(20.0)
    _, creep = case_slide(th, 1.0, seconds=2.0)
    out.append({"case": "box rests on a 20 deg slope, mu 1.0 (friction angle 45 deg)",
                "analytic_creep_m": 0.0, "mujoco_creep_m": round(float(creep), 6)})
    out.append({"case": "box dropped from 5 cm", "analytic": "no bounce (restitution 0)",
                "mujoco": case_drop()})
    out.append({"case": "toe (5 mm ball, 70 g) at rest, pressed with 4x its weight, let go",
                "analytic": "no sinking, no spring-back (rigid contact)", "mujoco": case_toe()})
    for name, servo in SERVO_PRESETS.items():
        out.append({"case": f"knee servo ({name}) stepped by 1 rad: largest error vs the ODE (rad)",
                    "analytic_rad": 0.0, "mujoco_rad": round(float(case_servo_step(servo)), 5)})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("replay", help="replay episode files open loop in MuJoCo")
    r.add_argument("episodes", nargs="+", help="episode .mcap files from tinydt collect")
    r.add_argument("--friction", choices=["static", "dynamic"], default="dynamic",
                   help="which of the episode's two floor coefficients MuJoCo's one gets "
                        "(default dynamic: stance feet slide, so that is the one dt-sim applies)")
    r.add_argument("--mujoco-dt", type=float, default=MUJOCO_DT,
                   help=f"MuJoCo's time step (s), default {MUJOCO_DT}: converged (1 ms is not, "
                        "see BENCHMARKS.md)")
    c = sub.add_parser("cases", help="the known-answer cases in MuJoCo")
    c.add_argument("--mujoco-dt", type=float, default=MUJOCO_DT, help="MuJoCo's time step (s)")
    args = ap.parse_args()
    globals()["MUJOCO_DT"] = args.mujoco_dt
    if args.what == "replay":
        for path in args.episodes:
            print(json.dumps(replay(path, args.friction)))
    else:
        print(json.dumps({"mujoco": mujoco.__version__, "cases": cases()}, indent=1))


if __name__ == "__main__":
    main()
