"""The simulator as a service: observe, execute, reset and describe the episode."""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from protocol import keys as K
from protocol import messages as m
from protocol.deadlines import deadline
from protocol.errors import ConfigError, InvalidRequest, NotFound
from services.common.service import Endpoint, Service
from services.robot import load_robot
from services.sim.depth_noise import DEPTH_NOISE_STREAM, DepthNoiseConfig, apply_depth_noise
from services.sim.disturbance import DisturbanceConfig, disturbed_objects
from services.sim.perturb import InitialState, PerturbConfig, perturbed_reset
from services.sim.scene import Pose, Scene, load_scene
from services.sim.simulator import OBSERVE_Q, Simulator, TrajectorySegment

SCENE_DIR = Path(__file__).resolve().parents[2] / "data" / "scenes"
SCENE_NAME = re.compile(r"[A-Za-z0-9_-]+")  # a scene file's stem: no separators, no ".."


@dataclass(frozen=True)
class SimConfig:
    """Simulator service settings.

    Attributes:
        scene: the first scene: a name (the file `<scene_dir>/<name>.json`) or a path to a
            scene file (this config is the operator's; a reset request takes names only).
        scene_dir: where scene names are looked up; resets read no scene file elsewhere.
        width_px: camera image width [px].
        height_px: camera image height [px].
        sleep: let bodies at rest sleep (`services.sim.world`); False simulates all.
        perturb: how each reset perturbs the scene's object poses from its seed
            (`services.sim.perturb`); the default keeps the scene file's exact state.
        depth_noise: the depth sensor model of observations (`services.sim.depth_noise`);
            the default returns the rendered depth unchanged.
        disturbance: when an object moved by an execution counts as disturbed
            (`services.sim.disturbance`).
    """

    scene: str = "demo"
    scene_dir: Path = SCENE_DIR
    width_px: int = 640
    height_px: int = 480
    sleep: bool = True
    perturb: PerturbConfig = field(default_factory=PerturbConfig)
    depth_noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)


def known_scenes(scene_dir: Path) -> list[str]:
    """Names of the scenes in `scene_dir` (stems of its ``*.json`` files), sorted."""
    return sorted(p.stem for p in scene_dir.glob("*.json") if SCENE_NAME.fullmatch(p.stem))


def resolve_scene(name: str, scene_dir: Path) -> Path:
    """Path of scene `name`, the file `<scene_dir>/<name>.json`; never a file elsewhere.

    Raises:
        InvalidRequest: `name` is not a name (a path, "..", empty, other characters).
        NotFound: no such scene; the evidence lists the known names (no server paths).
    """
    if not SCENE_NAME.fullmatch(name):
        raise InvalidRequest(
            f"scene must be a name of letters, digits, '_' or '-', not {name[:80]!r}",
            field="scene", known=known_scenes(scene_dir),
        )  # fmt: skip
    candidate = scene_dir / f"{name}.json"
    if candidate.is_file():
        return candidate
    raise NotFound(f"no scene {name!r}", field="scene", known=known_scenes(scene_dir))


def startup_scene(scene: str, scene_dir: Path) -> tuple[str, Path]:
    """(name, file) of the configured first scene: a name in `scene_dir`, or a ``.json``
    path (the operator's command line may point anywhere; a reset takes names only).

    Raises:
        ConfigError: `scene` is a path to no file.
    """
    if scene.endswith(".json"):
        path = Path(scene)
        if not path.is_file():
            raise ConfigError(f"no scene file {scene!r}", scene=scene)
        return path.stem, path
    return scene, resolve_scene(scene, scene_dir)


class SimService(Service):
    """MuJoCo world of one scene, driven over the bus."""

    name = K.SIM

    def __init__(self, config: SimConfig, instance: str = "0") -> None:
        super().__init__(instance)
        self.config = config
        self.robot = load_robot()
        self._load(*startup_scene(config.scene, config.scene_dir))

    def _load(self, name: str, path: Path, seed: int = 0) -> None:
        """Load scene file `path` as the scene called `name` (what resets compare with)."""
        self.scene: Scene = load_scene(path)
        self._scene_name = name
        c = self.config
        previous = self.__dict__.get("sim")  # none on the first load
        if previous is not None:
            previous.close()
        self.sim = Simulator(self.scene, self.robot, c.width_px, c.height_px, c.sleep)
        self._start(seed)

    def close(self) -> None:
        self.sim.close()

    def _start(self, seed: int) -> None:
        """Initial state of episode `seed`; observations count from here for their noise."""
        self._seed, self._frames = seed, 0
        self.initial: InitialState = perturbed_reset(self.sim, OBSERVE_Q, seed, self.config.perturb)

    def endpoints(self) -> list[Endpoint]:
        return [
            Endpoint(K.SIM_OBSERVE, m.ObserveRequest, self.observe),
            Endpoint(K.SIM_EXECUTE, m.ExecuteRequest, self.execute),
            Endpoint(K.SIM_RESET, m.ResetRequest, self.reset),
            Endpoint(K.SIM_EPISODE, m.EpisodeInfoRequest, self.episode_info),
            Endpoint(K.SIM_STATE, m.SimStateRequest, self.state),
            Endpoint(K.SIM_SCENE, m.SceneDocumentRequest, self.scene_document),
        ]

    def health_detail(self) -> dict[str, str]:
        c = self.config
        return {
            "scene": self.scene.name,
            "sim_time_s": f"{self.sim.data.time:.2f}",
            "perturb": f"{c.perturb.shift_m * 1000:g} mm, {c.perturb.yaw_deg:g} deg",
            "depth_noise": c.depth_noise.model,
        }

    def reset(self, request: m.ResetRequest) -> m.EpisodeInfo:
        """Reload the scene (or another) with the arm at the observe pose; the seed
        perturbs the initial state and seeds the observations' noise (when configured).

        `request.scene` is a scene name in the configured scene directory ("" = the loaded
        scene); a path is refused, so a reset reads no file outside that directory.
        """
        if request.scene and request.scene != self._scene_name:
            self._load(request.scene, resolve_scene(request.scene, self.config.scene_dir),
                       request.seed)  # fmt: skip
        else:
            self._start(request.seed)
        return self.episode_info(m.EpisodeInfoRequest())

    def episode_info(self, _request: m.EpisodeInfoRequest) -> m.EpisodeInfo:
        """The loaded scene, its target and the fixed geometry planners need."""
        s = self.scene
        b = s.bin
        return m.EpisodeInfo(
            scene=s.name,
            target_id=s.target.object_id,
            target_description=s.target.description,
            object_names={o.id: o.name for o in s.objects},
            table_z_m=float(s.table.center_m[2]),
            bin=m.BinSpec(
                center_m=(float(b.center_m[0]), float(b.center_m[1]), float(b.floor_z_m)),
                inner_size_m=(float(b.inner_size_m[0]), float(b.inner_size_m[1])),
                wall_height_m=float(b.wall_height_m),
            ),
            observe_q_rad=np.asarray(OBSERVE_Q, dtype=float),
            initial_state_hash=self.initial.state_hash,
            initial_state_note=self.initial.note,
        )

    def observe(self, _request: m.ObserveRequest) -> m.Observation:
        """Render RGB, depth and ground-truth segmentation and read the joint state.

        With depth noise on, the k-th observation since the reset draws its noise from
        a generator seeded by (reset seed, k): an episode's frames are reproducible.
        """
        f = self.sim.render()
        h, w = f.depth_m.shape
        depth = f.depth_m
        if self.config.depth_noise.enabled:
            rng = np.random.default_rng([self._seed % 2**64, DEPTH_NOISE_STREAM, self._frames])
            depth = apply_depth_noise(depth, f.K, rng, self.config.depth_noise)
        self._frames += 1
        return m.Observation(
            stamp_s=float(f.time_s),
            rgb=f.rgb,
            depth_m=depth.astype(np.float32),
            segmentation=f.segmentation.astype(np.int32),
            camera=m.CameraInfo(
                K=f.K.astype(float),
                T_world_camera=f.T_world_camera.astype(float),
                width_px=w,
                height_px=h,
            ),
            arm_q_rad=self.sim.arm_q().astype(float),
            gripper_width_m=float(self.sim.gripper_width_m()),
        )

    def execute(self, request: m.ExecuteRequest) -> m.ExecutionResult:
        """Run the trajectories on the physics and report what ended where."""
        t0, sim_t0 = time.perf_counter(), self.sim.data.time
        segments = [
            TrajectorySegment(times_s=s.times_s, q_rad=s.q_rad, gripper_after=s.gripper_after)
            for s in request.segments
        ]
        before = self.sim.object_poses()
        in_bin_before, _ = self.sim.classify_objects()
        out = self.sim.execute(segments, deadline())  # the caller's, from the bus
        held = out.grasped_after_close if out.grasped_after_close is not None else 0
        picked = {request.expected_object_id, held, out.held_object_id or 0}
        disturbed = disturbed_objects(
            before, out.object_poses, picked | set(in_bin_before) | set(out.dropped_ids),
            self.config.disturbance,
        )  # fmt: skip
        return m.ExecutionResult(
            held_object_id=int(held),
            in_bin_ids=[int(i) for i in out.in_bin_ids],
            dropped_ids=[int(i) for i in out.dropped_ids],
            final_q_rad=np.asarray(out.final_q_rad, dtype=float),
            max_tracking_error_rad=float(out.tracking_error_max_rad),
            elapsed_s=time.perf_counter() - t0,
            sim_time_s=float(self.sim.data.time - sim_t0),
            reason=out.reason,
            disturbed_ids=[int(i) for i in disturbed],
        )

    def state(self, _request: m.SimStateRequest) -> m.SimState:
        """Privileged ground truth: where every object is, which are in the bin or dropped."""
        in_bin, dropped = self.sim.classify_objects()
        poses = self.sim.object_poses()
        return m.SimState(
            scene=self.scene.name,
            object_positions_m={
                int(oid): (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]))
                for oid, T in poses.items()
            },
            object_quats_wxyz={int(oid): Pose.from_matrix(T).quat_wxyz for oid, T in poses.items()},
            in_bin_ids=[int(i) for i in in_bin],
            dropped_ids=[int(i) for i in dropped],
            sim_time_s=float(self.sim.data.time),
        )

    def scene_document(self, _request: m.SceneDocumentRequest) -> m.SceneDocument:
        """Privileged: the loaded scene file (true shapes, initial poses, target)."""
        return m.SceneDocument(
            scene=self.scene.name, scene_json=json.dumps(self.scene.to_dict(), sort_keys=True)
        )
