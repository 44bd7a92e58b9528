"""Scene messages: the episode's world description and perception's per-object view of it."""

from __future__ import annotations

import dataclasses
from dataclasses import field

import numpy as np

from protocol.codec import array, message, struct
from protocol.messages.sensing import Observation
from protocol.messages.volume import Boundary, OcclusionVolume


@struct
class BinSpec:
    """The deposit bin, an open box beside the table.

    Attributes:
        center_m: centre of the bin floor's top surface in the world frame [m].
        inner_size_m: inner extent along world x and y [m].
        wall_height_m: wall height above the floor [m].
    """

    center_m: tuple[float, float, float]
    inner_size_m: tuple[float, float]
    wall_height_m: float


@message("torc.EpisodeInfoRequest")
class EpisodeInfoRequest:
    """Ask the simulator which scene is loaded and what the target is."""


@message("torc.ResetRequest")
class ResetRequest:
    """Reset the simulator to a scene's initial state.

    Attributes:
        scene: the name of a scene in the simulator's scene directory (letters, digits, "_"
            and "-"; never a path); "" keeps the current one.
        seed: seed of the reset's randomness: the perturbation of the initial object poses
            (when the simulator perturbs) and the depth noise of every later observation
            (when it adds noise); the same seed gives the same episode start.
    """

    scene: str
    seed: int


@message("torc.EpisodeInfo", version=2)
class EpisodeInfo:
    """What the executive needs to know about the loaded scene.

    Attributes:
        scene: scene name.
        target_id: object id of the target.
        target_description: natural-language description of the target.
        object_names: object id -> name, for every object in the scene.
        table_z_m: height of the table top in the world frame [m].
        bin: the deposit bin.
        observe_q_rad: the arm pose from which the camera sees the table unobstructed [rad].
        initial_state_hash: fingerprint (16 hex digits) of the object poses the last reset
            started from: the same scene and seed give the same hash ("" = not reported).
        initial_state_note: why the last reset did not perturb as asked (every draw
            rejected, the exact scene used; or stacks kept exact), "" when it did.
    """

    scene: str
    target_id: int
    target_description: str
    object_names: dict[int, str]
    table_z_m: float
    bin: BinSpec
    observe_q_rad: np.ndarray = array("<f8", (7,))
    initial_state_hash: str = ""
    initial_state_note: str = ""


@struct
class ObjectSegment:
    """One segmented object, back-projected to the world frame.

    Attributes:
        object_id: instance id (the scene's id in simulation).
        pixel_count: number of pixels in the object's mask.
        bbox_px: (u_min, v_min, u_max, v_max) of the mask [px].
        points_world: Nx3 surface points in the world frame [m], float32.
        normals_world: Nx3 unit surface normals, pointing towards the camera, float32.
        centroid_world: mean of the points [m].
    """

    object_id: int
    pixel_count: int
    bbox_px: tuple[int, int, int, int]
    points_world: np.ndarray = array("<f4", (None, 3))
    normals_world: np.ndarray = array("<f4", (None, 3))
    centroid_world: tuple[float, float, float]


@message("torc.PerceiveRequest", version=4)
class PerceiveRequest:
    """Segment and back-project one observation and fuse it into the episode's volume.

    Attributes:
        observation: the frame to process.
        target_id: the target's instance id, to report whether it is visible (used when the
            segmentation is the simulator's, whose ids it names).
        episode_id: frames with the same id are fused into one occlusion volume; a new id
            starts a fresh one ("" = no fusion, the volume of this frame alone).
        target_description: the target's words, for a segmentation without the
            simulator's ids to find it by ("" = none given).
        table_z_m: the table top's height in the world [m], when known (None: perception
            finds the table itself).
        bin: the deposit bin, when known: a segmentation of its own (not the simulator's)
            looks into it for what was put there (`SceneState.bin_contents_world`).
    """

    observation: Observation
    target_id: int
    episode_id: str = ""
    target_description: str = ""
    table_z_m: float | None = None
    bin: BinSpec | None = None


@message("torc.SceneState", version=4)
class SceneState:
    """Perception's output: every visible object as a point cloud, plus the label image.

    Attributes:
        stamp_s: the observation's capture time [s].
        objects: the visible objects, sorted by id.
        labels: HxW int32 label image (0 = background), the per-object pixel masks; 0x0
            in the copies the executive sends the grasp and motion services (`geometry`).
        target_id: the target's id (with perception's own ids: the segment it believes is
            the target, 0 when it sees none).
        target_visible: whether the target has enough pixels to be called visible.
        camera_position_world: camera optical centre [m].
        occlusion: the episode's fused occlusion volume (None: perception kept none).
        boundaries: every pair of objects whose dilated masks touch, sorted by (a, b).
        world_ids: whether the object ids are the simulator's instance ids (its ground-truth
            segmentation); False: perception's own ids, stable over the episode.
        target_confidence: how sure perception is that `target_id` is the target (1 with
            the simulator's ids; 0 when the target is not visible).
        bin_contents_world: Nx3 points seen inside the bin [m], float32, one per 1 cm
            voxel: what earlier steps put there, for the deposit to avoid. None with the
            simulator's segmentation (its objects in the bin are segments like the rest)
            or when the request named no bin.
    """

    stamp_s: float
    objects: list[ObjectSegment]
    labels: np.ndarray = array("<i4", (None, None))
    target_id: int
    target_visible: bool
    camera_position_world: tuple[float, float, float]
    occlusion: OcclusionVolume | None = None
    boundaries: list[Boundary] = field(default_factory=list)
    world_ids: bool = True
    target_confidence: float = 1.0
    bin_contents_world: np.ndarray | None = array("<f4", (None, 3), optional=True)

    def object(self, object_id: int) -> ObjectSegment | None:
        """The segment with `object_id`, or None when it is not visible."""
        return next((o for o in self.objects if o.object_id == object_id), None)

    def geometry(self) -> SceneState:
        """This scene without its label image (labels 0x0): all that grasp and motion
        planning read, 1.2 MB less per request at 640x480."""
        return dataclasses.replace(self, labels=_NO_LABELS)


_NO_LABELS = np.zeros((0, 0), np.int32)
_NO_LABELS.flags.writeable = False


@message("torc.SimStateRequest")
class SimStateRequest:
    """Ask the simulator for privileged ground truth (tests, ORACLE, metrics; never policies)."""


@message("torc.SimState")
class SimState:
    """Privileged simulator state.

    Attributes:
        scene: name of the loaded scene.
        object_positions_m: object id -> world position of its base frame [m].
        object_quats_wxyz: object id -> world orientation of its base frame (unit, w first).
        in_bin_ids: objects resting in the bin.
        dropped_ids: objects off the table and outside the bin.
        sim_time_s: simulated time since the last reset [s].
    """

    scene: str
    object_positions_m: dict[int, tuple[float, float, float]]
    object_quats_wxyz: dict[int, tuple[float, float, float, float]]
    in_bin_ids: list[int]
    dropped_ids: list[int]
    sim_time_s: float


@message("torc.SceneDocumentRequest")
class SceneDocumentRequest:
    """Ask the simulator for the loaded scene file (privileged: true shapes and poses)."""


@message("torc.SceneDocument")
class SceneDocument:
    """The loaded scene as its `torc.scene/1` JSON text.

    Attributes:
        scene: scene name.
        scene_json: the scene file's content, as `services.sim.scene.Scene.to_dict` writes it.
    """

    scene: str
    scene_json: str
