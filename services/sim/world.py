"""Build the MuJoCo world of one scene: table, bin, objects, the Panda, camera and lights.

The robot is built by walking the Pinocchio model of the shared URDF (`services.robot`),
so body poses, inertias and collision meshes are the ones the planners use.

Collision groups (contype / conaffinity bits): the world and the objects carry bit 0, the
robot bit 1 and accepts both, so the arm touches the world, the objects and itself. Links
joined by a joint never collide (MuJoCo's parent filter); the two fingers are excluded
from each other, as the real gripper's fingers meet when it closes on nothing. The
planners keep their own capsule model (`services.robot`); of 3000 random configurations
the planner accepts 2478, and at 15 of those (0.6 %) link 7 touches link 5 in the
simulator (`benchmarks/self_collision.py`, `results/self_collision.txt`).

Contact friction: MuJoCo combines two geoms' friction by taking the larger one unless
their `priority` differs, when the higher-priority geom's parameters are used. Objects
carry priority 1, so a contact of an object with the finger pads, the table or the bin
uses the object's own friction (the scene's coefficient, 0.5-1.0 in the dataset) and
contact parameters; contacts between two objects take the larger of the two. Before, the
pads' 2.0 decided every grasp whatever the object's friction.

Gravity compensation stays exact on the arm's links and the hand (`gravcomp` 1): the
Panda's controller compensates them from its identified model and the configured hand
load. A held object is a separate body and is not compensated, as on the real robot.

Geom groups: 0 static world, 1 object visuals, 2 robot, 3 hidden object collision pieces.

Sleeping (MuJoCo's `mjENBL_SLEEP`, on by default): an object tree that has stayed below
the sleep velocity tolerance for `mjMINAWAKE` steps is no longer integrated, and its whole
contact island wakes when an awake body (the arm, a falling object) touches it. The arm
is actuated and never sleeps. Clutter at rest then costs nothing while the arm moves: on
two recorded episodes the sim's execution took 5.7x and 3.1x less time with the same
held, binned and dropped objects at every step (`benchmarks/sim_sleep.py`, outputs in
`results/sim_sleep_*.txt`).
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh

from services.robot.model import RobotModel
from services.sim.meshes import shape_parts
from services.sim.scene import BoxShape, CylinderShape, ObjectSpec, Scene

# 500 Hz physics (implicit-fast integration). 250 Hz would halve the physics' share of the
# simulator's time, but the grip holds less: on the same 322 episodes of the 40 scenes,
# held objects fell on the way to the bin in 9.7-13.0 % of steps instead of 7.4-9.1 %
# (every policy), and RANDOM knocked objects off the table twice as often
# (`results/2026-12-25-ts4/compare_2026-12-25-bench.md`).
TIMESTEP_S = 0.002
CAMERA_NAME = "scene_camera"
CAMERA_POS_M = (-0.25, 0.0, 0.90)
CAMERA_TARGET_M = (0.55, -0.22, 0.0)  # table and the whole bin in view
CAMERA_FOVY_DEG = 55.0
HIDDEN_GROUP = 3
# The key light's shadow map [pixels per side]; MuJoCo's default is 4096. Without a GPU
# (Mesa's llvmpipe) the 4096^2 map was most of a frame's time; at 2048 a frame is 1.3-1.4x
# faster and 0.2 % of its RGB pixels differ, along shadow edges; depth and ids are the same
# (`benchmarks/render_speed.py --shadow-sizes`, `results/render_speed_shadow.txt`).
SHADOW_MAP_PX = 2048

# Arm position servos, per joint [N m / rad] (damping kv = kp / 10), after MuJoCo Menagerie.
ARM_KP = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
ARM_ARMATURE = 0.1  # reflected rotor inertia [kg m^2]
ARM_DAMPING = 1.0  # joint viscous damping [N m s / rad]
FINGER_KP = 5000.0  # [N/m]
FINGER_FORCE_N = 70.0  # per finger, like the real Panda hand
FINGER_DAMPING = 400.0  # [N s/m]: caps the closing speed near 70 / 400 = 0.18 m/s (URDF 0.2)
# Reflected inertia of the finger drive [kg]. MuJoCo's soft contacts give way in proportion
# to 1 / effective mass, so a bare 15 g finger pushed with 70 N sinks ~3 mm into a mug wall
# and tunnels through it; 0.5 kg keeps the penetration near 0.3 mm.
FINGER_ARMATURE = 0.5
FINGER_CLOSED_CTRL_M = -0.01  # target below the joint limit: saturated force on objects > 8 mm
FINGER_OPEN_CTRL_M = 0.04
# Finger pad friction (sliding, torsional, rolling) [-]: used only against geoms without
# priority (the table, the bin); against an object the object's friction applies.
PAD_FRICTION = (1.0, 0.02, 0.0001)
OBJECT_PRIORITY = 1  # objects' contact parameters win over the robot's and the world's
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 3  # bit 1; touches bit 0 (world, objects) and bit 1
ROBOT_RGBA = (0.85, 0.85, 0.88, 1.0)


_ROBOT_BODIES = (
    *tuple(f"panda_link{i}" for i in range(1, 8)),
    "panda_leftfinger",
    "panda_rightfinger",
)


def object_body_name(object_id: int) -> str:
    """Name of the MuJoCo body of scene object `object_id`."""
    return f"object_{object_id}"


def _quat(rotation: np.ndarray) -> list[float]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, float).reshape(9))
    return quat.tolist()


def camera_rotation(pos_m: tuple[float, ...], target_m: tuple[float, ...]) -> np.ndarray:
    """R_world_cam of a MuJoCo camera (x right, y up, looking along -z) aimed at `target_m`."""
    forward = np.subtract(target_m, pos_m)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.column_stack([right, up, -forward])


def _add_trimesh(spec: mujoco.MjSpec, name: str, mesh: trimesh.Trimesh) -> str:
    m = spec.add_mesh()
    m.name = name
    m.uservert = np.asarray(mesh.vertices, np.float32).reshape(-1).tolist()
    m.userface = np.asarray(mesh.faces, np.int32).reshape(-1).tolist()
    return name


def _add_static_world(spec: mujoco.MjSpec, scene: Scene) -> None:
    world = spec.worldbody
    t = scene.table
    top = t.center_m[2]
    floor_z = top - t.height_m
    grey = (0.55, 0.55, 0.55, 1.0)

    def box(
        name: str,
        center: tuple[float, float, float],
        half: tuple[float, float, float],
        rgba: tuple[float, ...],
    ) -> None:
        g = world.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=center, size=half)
        g.rgba = rgba
        g.group = 0
        g.condim = 4

    floor = world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=(0, 0, floor_z), size=(3, 3, 0.05)
    )
    floor.rgba = (0.32, 0.34, 0.36, 1.0)
    box(
        "table",
        (t.center_m[0], t.center_m[1], top - 0.5 * t.height_m),
        (0.5 * t.size_m[0], 0.5 * t.size_m[1], 0.5 * t.height_m),
        (0.62, 0.48, 0.34, 1.0),
    )
    box("pedestal", (-0.02, 0.0, top - 0.5 * t.height_m), (0.14, 0.12, 0.5 * t.height_m), grey)

    b = scene.bin
    cx, cy = b.center_m
    hx, hy = 0.5 * b.inner_size_m[0], 0.5 * b.inner_size_m[1]
    wt, wh = b.wall_thickness_m, b.wall_height_m
    blue = (0.25, 0.35, 0.55, 1.0)
    base_h = b.floor_z_m - floor_z
    box("bin_floor", (cx, cy, floor_z + 0.5 * base_h), (hx + wt, hy + wt, 0.5 * base_h), blue)
    zc = b.floor_z_m + 0.5 * wh
    box("bin_wall_xp", (cx + hx + 0.5 * wt, cy, zc), (0.5 * wt, hy + wt, 0.5 * wh), blue)
    box("bin_wall_xn", (cx - hx - 0.5 * wt, cy, zc), (0.5 * wt, hy + wt, 0.5 * wh), blue)
    box("bin_wall_yp", (cx, cy + hy + 0.5 * wt, zc), (hx, 0.5 * wt, 0.5 * wh), blue)
    box("bin_wall_yn", (cx, cy - hy - 0.5 * wt, zc), (hx, 0.5 * wt, 0.5 * wh), blue)

    rot = camera_rotation(CAMERA_POS_M, CAMERA_TARGET_M)
    cam = world.add_camera(name=CAMERA_NAME, pos=CAMERA_POS_M, quat=_quat(rot))
    cam.fovy = CAMERA_FOVY_DEG
    key = world.add_light(name="key", pos=(0.6, -0.3, 2.0), dir=(0.0, 0.15, -1.0))
    key.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    key.diffuse = (0.6, 0.6, 0.6)
    key.castshadow = True
    fill = world.add_light(name="fill", pos=(0.0, 0.5, 1.5), dir=(0.4, -0.4, -1.0))
    fill.diffuse = (0.3, 0.3, 0.3)
    fill.castshadow = False


def _add_object(spec: mujoco.MjSpec, obj: ObjectSpec) -> None:
    body = spec.worldbody.add_body(
        name=object_body_name(obj.id), pos=obj.pose.position_m, quat=obj.pose.quat_wxyz
    )
    body.add_freejoint(name=f"{object_body_name(obj.id)}_free")
    parts = shape_parts(obj.shape)
    vis = parts.visual.copy()
    vis.density = obj.mass_kg / vis.volume
    body.explicitinertial = True
    body.mass = obj.mass_kg
    body.ipos = vis.center_mass.tolist()
    inertia = vis.moment_inertia
    body.fullinertia = [
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    ]
    friction = (obj.friction, 0.01, 0.0001)
    shape = obj.shape
    if isinstance(shape, BoxShape | CylinderShape):
        if isinstance(shape, BoxShape):
            kind, size, half_h = (
                mujoco.mjtGeom.mjGEOM_BOX,
                [0.5 * s for s in shape.size_m],
                0.5 * shape.size_m[2],
            )
        else:
            kind, size, half_h = (
                mujoco.mjtGeom.mjGEOM_CYLINDER,
                [shape.radius_m, 0.5 * shape.height_m, 0.0],
                0.5 * shape.height_m,
            )
        g = body.add_geom(name=f"{body.name}_geom", type=kind, size=size, pos=(0, 0, half_h))
        g.rgba, g.friction, g.condim, g.group = obj.rgba, friction, 4, 1
        g.priority = OBJECT_PRIORITY
        return
    vname = _add_trimesh(spec, f"{body.name}_visual", parts.visual)
    g = body.add_geom(name=f"{body.name}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=vname)
    g.rgba, g.group, g.contype, g.conaffinity = obj.rgba, 1, 0, 0
    for k, piece in enumerate(parts.collision):
        cname = _add_trimesh(spec, f"{body.name}_col{k}", piece)
        c = body.add_geom(name=cname, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=cname)
        c.rgba, c.friction, c.condim, c.group = (0.5, 0.5, 0.5, 0.3), friction, 4, HIDDEN_GROUP
        c.priority = OBJECT_PRIORITY


def _add_robot(spec: mujoco.MjSpec, robot: RobotModel) -> None:
    """Walk the Pinocchio model and add one MuJoCo body per joint, plus actuators."""
    pmodel = robot.model
    bodies: dict[int, mujoco.MjsBody] = {}
    base = spec.worldbody.add_body(name="panda_link0")
    bodies[0] = base
    for j in range(1, pmodel.njoints):
        parent = bodies[pmodel.parents[j]]
        placement = pmodel.jointPlacements[j]
        body = parent.add_body(
            name=_ROBOT_BODIES[j - 1],
            pos=placement.translation.tolist(),
            quat=_quat(placement.rotation),
        )
        inertia = pmodel.inertias[j]
        body.explicitinertial = True
        body.mass = float(inertia.mass)
        body.ipos = inertia.lever.tolist()
        full = inertia.inertia
        body.fullinertia = [full[0, 0], full[1, 1], full[2, 2], full[0, 1], full[0, 2], full[1, 2]]
        body.gravcomp = 1.0
        joint = body.add_joint(name=pmodel.names[j])
        axis = pmodel.joints[j].extract()
        if j <= 7:
            joint.type = mujoco.mjtJoint.mjJNT_HINGE
            joint.axis = (0.0, 0.0, 1.0)
            joint.armature, joint.damping = ARM_ARMATURE, [ARM_DAMPING, 0.0, 0.0]
        else:
            joint.type = mujoco.mjtJoint.mjJNT_SLIDE
            joint.axis = axis.axis.tolist() if hasattr(axis, "axis") else [0.0, 1.0, 0.0]
            # A slow, damped finger cannot tunnel through a thin mug wall in one step.
            joint.armature, joint.damping = FINGER_ARMATURE, [FINGER_DAMPING, 0.0, 0.0]
            joint.solref_limit = (0.005, 1.0)
        joint.range = (
            float(pmodel.lowerPositionLimit[j - 1]),
            float(pmodel.upperPositionLimit[j - 1]),
        )
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        bodies[j] = body
    for geom in robot.collision.geometryObjects:
        body = bodies[geom.parentJoint]
        pos, quat = geom.placement.translation.tolist(), _quat(geom.placement.rotation)
        if geom.meshPath and geom.meshPath.lower().endswith(".stl"):
            mesh = spec.add_mesh(name=geom.name, file=geom.meshPath)
            mesh.scale = geom.meshScale.tolist()
            g = body.add_geom(
                name=geom.name,
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=geom.name,
                pos=pos,
                quat=quat,
            )
        else:
            g = body.add_geom(
                name=geom.name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=geom.geometry.halfSide.tolist(),
                pos=pos,
                quat=quat,
            )
            g.friction, g.condim = PAD_FRICTION, 4
            g.solref, g.solimp = (0.01, 1.0), (0.95, 0.99, 0.001, 0.5, 2.0)
        g.rgba, g.group, g.contype, g.conaffinity = ROBOT_RGBA, 2, ROBOT_CONTYPE, ROBOT_CONAFFINITY
        g.mass = 0.0
    spec.add_exclude(bodyname1="panda_leftfinger", bodyname2="panda_rightfinger")
    hand = pmodel.frames[robot.frame_id(robot.spec.hand_frame)].placement
    tcp = pmodel.frames[robot.frame_id(robot.spec.tcp_frame)].placement
    for name, placement in ((robot.spec.hand_frame, hand), (robot.spec.tcp_frame, tcp)):
        bodies[7].add_site(
            name=name, pos=placement.translation.tolist(), quat=_quat(placement.rotation)
        )
    _add_actuators(spec, robot)


def _add_actuators(spec: mujoco.MjSpec, robot: RobotModel) -> None:
    effort = robot.model.effortLimit
    for i, name in enumerate(robot.spec.arm_joints):
        act = spec.add_actuator(name=f"{name}_servo", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=ARM_KP[i], kv=ARM_KP[i] / 10.0)
        act.ctrlrange = (float(robot.lower_rad[i]), float(robot.upper_rad[i]))
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = (-float(effort[i]), float(effort[i]))
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for name in robot.spec.finger_joints:
        act = spec.add_actuator(name=f"{name}_servo", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=FINGER_KP, kv=0.0)
        act.ctrlrange = (FINGER_CLOSED_CTRL_M, FINGER_OPEN_CTRL_M)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = (-FINGER_FORCE_N, FINGER_FORCE_N)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    eq = spec.add_equality(
        name="finger_coupling",
        type=mujoco.mjtEq.mjEQ_JOINT,
        name1=robot.spec.finger_joints[0],
        name2=robot.spec.finger_joints[1],
    )
    eq.data = np.array([0.0, 1.0, 0.0, 0.0, 0.0] + [0.0] * (len(eq.data) - 5))


def build_spec(scene: Scene, robot: RobotModel, sleep: bool = True) -> mujoco.MjSpec:
    """The uncompiled world of `scene` with `robot` (callers may add to it before compiling).

    `sleep` lets bodies at rest sleep (see the module docstring); False simulates every
    body at every step.
    """
    spec = mujoco.MjSpec()
    spec.modelname = f"torc_{scene.name}"
    spec.compiler.degree = False  # joint ranges in [rad]
    opt = spec.option
    opt.timestep = TIMESTEP_S
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10.0
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.iterations, opt.ls_iterations = 100, 50
    if sleep:
        opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 960
    spec.visual.map.znear, spec.visual.map.zfar = 0.01, 50.0
    spec.visual.quality.shadowsize = SHADOW_MAP_PX
    _add_static_world(spec, scene)
    _add_robot(spec, robot)
    for obj in scene.objects:
        _add_object(spec, obj)
    return spec


def build_model(scene: Scene, robot: RobotModel, sleep: bool = True) -> mujoco.MjModel:
    """Compile the MuJoCo model of `scene` with `robot` (timestep `TIMESTEP_S`)."""
    return build_spec(scene, robot, sleep).compile()
