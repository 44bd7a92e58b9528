"""The fixed scene camera: RGB, metric depth and object-id segmentation from MuJoCo.

Frames follow the OpenCV camera convention (x right, y down, z forward); MuJoCo's camera
frame (x right, y up, looking along -z) is converted here and nowhere else.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

from protocol.errors import ConfigError
from services.sim.world import CAMERA_NAME, HIDDEN_GROUP, object_body_name

_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])  # R_mjcam_cvcam


@contextlib.contextmanager
def _gl_released() -> Iterator[None]:
    """Run the block, then leave no EGL context current on this thread.

    mujoco.Renderer makes its EGL context current on the thread that renders (a request
    handler) and leaves it there. A context current on one thread cannot be made current on
    another (EGL_BAD_ACCESS), so freeing the renderer later from the main thread, as its
    `__del__` at process exit does, failed with a traceback in every sim log.
    """
    try:
        yield
    finally:
        if os.environ.get("MUJOCO_GL") == "egl":
            from mujoco import egl

            if egl.EGL_DISPLAY is not None:
                E = egl.EGL
                E.eglMakeCurrent(
                    egl.EGL_DISPLAY, E.EGL_NO_SURFACE, E.EGL_NO_SURFACE, E.EGL_NO_CONTEXT
                )


@dataclass(frozen=True)
class Frame:
    """One camera observation.

    Attributes:
        rgb: colour image, uint8 (H, W, 3).
        depth_m: depth along the optical axis [m], float32 (H, W); background is far (> 10 m).
        segmentation: object id per pixel, int32 (H, W); 0 = table, robot, bin, background.
        K: pinhole intrinsics [pixels], (3, 3); pixel centres at integer coordinates.
        T_world_camera: pose of the OpenCV camera frame in the world, (4, 4) [m].
        time_s: simulation time of the observation [s].
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    segmentation: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    time_s: float


def intrinsics(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """K [pixels] of a MuJoCo camera with vertical field of view `fovy_deg` [deg]."""
    f = 0.5 * height / np.tan(0.5 * np.deg2rad(fovy_deg))
    return np.array([[f, 0.0, 0.5 * (width - 1)], [0.0, f, 0.5 * (height - 1)], [0.0, 0.0, 1.0]])


class Camera:
    """Off-screen renderer of the scene camera; create once per model and reuse.

    Args:
        model: compiled world from `world.build_model`.
        object_ids: scene object ids, whose body geoms map to their id in segmentation.
        width: image width [pixels].
        height: image height [pixels].
    """

    def __init__(
        self, model: mujoco.MjModel, object_ids: list[int], width: int = 640, height: int = 480
    ) -> None:
        self._model = model
        self._cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)
        if self._cam_id < 0:
            raise ConfigError(f"model has no camera {CAMERA_NAME!r}")
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ConfigError(
                f"{width}x{height} exceeds the offscreen buffer",
                max_size=(model.vis.global_.offwidth, model.vis.global_.offheight),
            )
        self.width, self.height = width, height
        self.K = intrinsics(float(model.cam_fovy[self._cam_id]), width, height)
        with _gl_released():
            self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[HIDDEN_GROUP] = 0
        body_to_object = np.zeros(model.nbody, np.int32)
        for oid in object_ids:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, object_body_name(oid))
            body_to_object[bid] = oid
        self._geom_to_object = np.append(body_to_object[model.geom_bodyid], 0).astype(np.int32)

    def T_world_camera(self, data: mujoco.MjData) -> np.ndarray:
        """Pose of the OpenCV camera frame in the world (4, 4) [m]."""
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[self._cam_id].reshape(3, 3) @ _MJ_TO_CV
        T[:3, 3] = data.cam_xpos[self._cam_id]
        return T

    def render(self, data: mujoco.MjData) -> Frame:
        """Render RGB, depth and segmentation of the current state (about 0.1 s on CPU)."""
        r = self._renderer
        with _gl_released():
            r.update_scene(data, camera=self._cam_id, scene_option=self._option)
            rgb = r.render().copy()
            r.enable_depth_rendering()
            depth = r.render().astype(np.float32)
            r.disable_depth_rendering()
            segmentation = self._segmentation()
        return Frame(
            rgb, depth, segmentation, self.K.copy(), self.T_world_camera(data), float(data.time)
        )

    def segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """Object id per pixel (H, W) of the current state, 0 = no object; one render."""
        with _gl_released():
            self._renderer.update_scene(data, camera=self._cam_id, scene_option=self._option)
            return self._segmentation()

    def _segmentation(self) -> np.ndarray:
        r = self._renderer
        r.enable_segmentation_rendering()
        seg = r.render()
        r.disable_segmentation_rendering()
        geom_ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return self._geom_to_object[geom_ids]  # index -1 hits the appended 0

    def close(self) -> None:
        """Release the GL context (from any thread)."""
        with _gl_released():
            self._renderer.close()
