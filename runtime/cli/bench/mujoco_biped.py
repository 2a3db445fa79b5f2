#!/usr/bin/env python3
"""The MuJoCo twin of the simplified CB, for `cb bench sim` (mujoco_ratio).

Builds an MJCF model from assets/cb_biped.urdf (same links, masses, inertias, joint axes,
limits, box feet; floating torso), with the sim's actuator model (armature 0.05 kg m^2,
damping 2 N m s/rad per joint), dt = 1 ms, and holds the rest posture with the same PD
(kp 2000, kd 50, clamped to the URDF efforts) computed outside the timed region. Times each
mj_step of the standing robot. MuJoCo's own solver settings are left at their defaults.

Usage: mujoco_biped.py STEPS  ->  {"step_us_p50": .., "step_us_p99": .., "standing": true}
"""
import json
import os
import sys
import time
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
URDF = os.path.join(HERE, "..", "..", "..", "assets", "cb_biped.urdf")
REST = {"hip_pitch": -0.2, "knee_pitch": 0.4, "ankle_pitch": -0.2}
ORDER = ["r_hip_roll", "r_hip_pitch", "r_knee_pitch", "r_ankle_pitch", "r_ankle_roll",
         "l_hip_roll", "l_hip_pitch", "l_knee_pitch", "l_ankle_pitch", "l_ankle_roll"]


def mjcf_from_urdf(path):
    robot = ET.parse(path).getroot()
    links = {l.get("name"): l for l in robot.findall("link")}
    children = {}
    for j in robot.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)

    def inertial(link):
        i = link.find("inertial")
        o = i.find("origin").get("xyz")
        m = i.find("mass").get("value")
        t = i.find("inertia")
        d = f'{t.get("ixx")} {t.get("iyy")} {t.get("izz")}'
        return f'<inertial pos="{o}" mass="{m}" diaginertia="{d}"/>'

    def geoms(link):
        out = []
        for c in link.findall("collision"):
            pos = c.find("origin").get("xyz")
            size = [float(v) / 2 for v in c.find("geometry/box").get("size").split()]
            out.append(f'<geom type="box" pos="{pos}" size="{size[0]} {size[1]} {size[2]}" friction="1 0.005 0.0001"/>')
        return "".join(out)

    def body(name, joint=None):
        link = links[name]
        head = ""
        if joint is not None:
            pos = joint.find("origin").get("xyz")
            axis = joint.find("axis").get("xyz")
            lim = joint.find("limit")
            head = (f'<body name="{name}" pos="{pos}"><joint name="{joint.get("name")}" type="hinge" '
                    f'axis="{axis}" range="{lim.get("lower")} {lim.get("upper")}" armature="0.05" damping="2"/>')
        else:
            head = f'<body name="{name}" pos="0 0 0.8645"><freejoint/>'
        kids = "".join(body(j.find("child").get("link"), j) for j in children.get(name, []))
        return head + inertial(link) + geoms(link) + kids + "</body>"

    efforts = {j.get("name"): float(j.find("limit").get("effort")) for j in robot.findall("joint")}
    acts = "".join(f'<motor joint="{n}" ctrlrange="-{efforts[n]} {efforts[n]}" ctrllimited="true"/>' for n in ORDER)
    return (
        '<mujoco model="cb_biped"><option timestep="0.001" gravity="0 0 -9.81"/>'
        '<default><geom contype="1" conaffinity="1"/></default>'
        '<worldbody><geom type="plane" size="50 50 0.1" friction="1 0.005 0.0001"/>'
        + body("torso")
        + "</worldbody><contact>"
        # Feet and torso touch the floor only (self-contacts off, as in the rapier sim).
        + "".join(f'<exclude body1="torso" body2="{b}"/>' for b in links if b != "torso")
        + "</contact><actuator>" + acts + "</actuator></mujoco>"
    ), efforts


def main():
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 5000
    xml, efforts = mjcf_from_urdf(URDF)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    qadr = [model.jnt_qposadr[model.joint(n).id] for n in ORDER]
    vadr = [model.jnt_dofadr[model.joint(n).id] for n in ORDER]
    rest = np.array([REST.get(n[2:], 0.0) for n in ORDER])
    lim = np.array([efforts[n] for n in ORDER])
    for k, a in enumerate(qadr):
        data.qpos[a] = rest[k]
    mujoco.mj_forward(model, data)
    times = []
    for k in range(steps + 500):
        q = data.qpos[qadr]
        v = data.qvel[vadr]
        data.ctrl[:] = np.clip(2000.0 * (rest - q) - 50.0 * v, -lim, lim)
        t0 = time.perf_counter_ns()
        mujoco.mj_step(model, data)
        dt = time.perf_counter_ns() - t0
        if k >= 500:
            times.append(dt)
    t = np.array(times) / 1e3
    print(json.dumps({
        "step_us_p50": float(np.percentile(t, 50)),
        "step_us_p99": float(np.percentile(t, 99)),
        "standing": bool(data.qpos[2] > 0.75),
        "torso_z": float(data.qpos[2]),
        "mujoco_version": mujoco.__version__,
    }))


if __name__ == "__main__":
    main()
