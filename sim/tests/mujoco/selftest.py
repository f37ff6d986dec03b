"""The MJCF model of `slimdog-sim mjcf` in MuJoCo itself: what it is (its mass, joints,
tendons, servos) and the self-test's rig checks measured on it, printed as one JSON object.

    python3 selftest.py MODEL_32_5.xml MODEL_39.xml MODEL_47_5.xml

Each file is the same robot with the rope at 32.5, 39 and 47.5 cm (the support height is the
rest length of the lines, written into the file). The checks mirror `slimdog-sim selftest`
(sim/src/selftest.rs): servos off, the robot hung from the standing pose for 10 s; servos on
in the standing pose for 3 s. The share of the weight on the feet is the ground's vertical
contact force over the weight, averaged over the last second.
"""

import json
import sys
import time

import mujoco
import numpy as np


def load(path):
    model = mujoco.MjModel.from_xml_path(path)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    mujoco.mj_forward(model, data)
    return model, data


def set_powered(model, on):
    """Servos on: the position servos drive and the back-EMF damps; off: no drive, the gear
    train's drag (the file's joint damping)."""
    if not hasattr(set_powered, "limp"):
        set_powered.limp = {}
    key = id(model)
    if key not in set_powered.limp:
        set_powered.limp[key] = (
            model.actuator_gainprm.copy(),
            model.actuator_biasprm.copy(),
            model.dof_damping.copy(),
        )
    gain, bias, damping = set_powered.limp[key]
    if on:
        model.actuator_gainprm[:] = gain
        model.actuator_biasprm[:] = bias
        powered = model.numeric("servo_powered_damping").data[0]
        model.dof_damping[6:] = powered
    else:
        model.actuator_gainprm[:, 0] = 0.0
        model.actuator_biasprm[:, 1:3] = 0.0
        model.dof_damping[:] = damping


def ground_force_z(model, data):
    ground = model.geom("ground").id
    total = 0.0
    f = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        if ground not in (c.geom1, c.geom2):
            continue
        mujoco.mj_contactForce(model, data, i, f)
        normal = c.frame[0:3]
        total += abs(f[0] * normal[2])
    return total


def run(model, data, seconds, last_s):
    """Step for `seconds`; the mean ground force over the last `last_s`, N, and the lowest up-axis z."""
    steps = int(round(seconds / model.opt.timestep))
    tail = int(round(last_s / model.opt.timestep))
    forces = []
    up_min = 1.0
    body = model.body("body").id
    for k in range(steps):
        mujoco.mj_step(model, data)
        up_min = min(up_min, data.xmat[body][8])
        if k >= steps - tail:
            forces.append(ground_force_z(model, data))
    return float(np.mean(forces)), float(up_min)


def main():
    low, mid, high = sys.argv[1:4]
    out = {}
    model, data = load(mid)
    weight = float(sum(model.body_mass) * -model.opt.gravity[2])
    out["total_mass_kg"] = float(sum(model.body_mass))
    out["hinges"] = int(sum(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE))
    out["tendons"] = int(model.ntendon)
    out["servos"] = int(model.nu)
    out["timestep_s"] = float(model.opt.timestep)

    # Servos off, hung at 32.5 cm from the standing pose: the rope's share over the last second.
    model, data = load(low)
    set_powered(model, False)
    ground, up_min = run(model, data, 10.0, 1.0)
    out["limp_rope_share"] = 1.0 - ground / weight
    out["limp_up_z_min_32_5"] = up_min

    # Servos off at 39 cm: where the passive robot hangs.
    model, data = load(mid)
    set_powered(model, False)
    run(model, data, 10.0, 1.0)
    out["limp_body_height_39_m"] = float(data.xpos[model.body("body").id][2])

    # Standing, servos on, at 32.5 cm: the feet's share; the body's height.
    model, data = load(low)
    set_powered(model, True)
    ground, _ = run(model, data, 3.0, 1.0)
    out["stand_robot_share"] = ground / weight
    out["stand_body_height_m"] = float(data.xpos[model.body("body").id][2])

    # Standing at 47.5 cm: the rope's share.
    model, data = load(high)
    set_powered(model, True)
    ground, _ = run(model, data, 3.0, 1.0)
    out["high_support_rope_share"] = 1.0 - ground / weight

    # The cost of one control period of physics (one step of 5 ms), standing: median of 5
    # runs of 2000 steps, µs (Python's own call overhead included).
    model, data = load(low)
    set_powered(model, True)
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            mujoco.mj_step(model, data)
        runs.append((time.perf_counter() - t0) / 2000 * 1e6)
    out["step_us_median"] = float(np.median(runs))
    out["mujoco_version"] = mujoco.__version__
    print(json.dumps(out))


if __name__ == "__main__":
    main()
