"""The fixed scene camera: RGB, metric depth and object-id segmentation from MuJoCo.

Frames follow the OpenCV camera convention (x right, y down, z forward); MuJoCo's camera
frame (x right, y up, looking along -z) is converted here and nowhere else.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from mujoco import gl_context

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

    A frame takes two OpenGL passes: the colour pass, and one pass with MuJoCo's
    segmentation colouring whose colour buffer gives each pixel's geom and whose depth
    buffer gives the depth. (`mujoco.Renderer` renders its depth images with these same
    segmentation flags, so a third pass would draw the same depth again.) Depth and ids are
    converted as `mujoco.Renderer` converts them.

    Args:
        model: compiled world from `world.build_model`.
        object_ids: scene object ids, whose body geoms map to their id in segmentation.
        width: image width [pixels].
        height: image height [pixels].
    """

    def __init__(
        self, model: mujoco.MjModel, object_ids: list[int], width: int = 640, height: int = 480
    ) -> None:
        self._gl: Any = None  # GL context and MuJoCo's render context, None once closed
        self._mjr: mujoco.MjrContext | None = None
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
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = self._cam_id
        self._option = mujoco.MjvOption()
        self._option.geomgroup[HIDDEN_GROUP] = 0
        self._rect = mujoco.MjrRect(0, 0, width, height)
        with _gl_released():
            self._gl = gl_context.GLContext(width, height) if gl_context.GLContext else None
            if self._gl is not None:
                self._gl.make_current()
            self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr)
            self._mjr.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        body_to_object = np.zeros(model.nbody, np.int32)
        for oid in object_ids:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, object_body_name(oid))
            body_to_object[bid] = oid
        self._geom_to_object = body_to_object[model.geom_bodyid]
        # Depth: OpenGL's reversed-Z depth buffer to metric depth, in mujoco.Renderer's
        # float32 coefficients and float64 arithmetic.
        extent = model.stat.extent
        znear = np.float32(model.vis.map.znear * extent)
        zfar = np.float32(model.vis.map.zfar * extent)
        c_coef = -(zfar + znear) / (zfar - znear)
        d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
        self._c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
        self._d_coef = np.float32(-0.5) * d_coef
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._ids = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)

    def T_world_camera(self, data: mujoco.MjData) -> np.ndarray:
        """Pose of the OpenCV camera frame in the world (4, 4) [m]."""
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[self._cam_id].reshape(3, 3) @ _MJ_TO_CV
        T[:3, 3] = data.cam_xpos[self._cam_id]
        return T

    def render(self, data: mujoco.MjData) -> Frame:
        """Render RGB, depth and segmentation of the current state (two passes)."""
        with _gl_released():
            self._update(data)
            mujoco.mjr_render(self._rect, self._scene, self._mjr)
            mujoco.mjr_readPixels(self._rgb, None, self._rect, self._mjr)
            segmentation = self._render_ids(with_depth=True)
        rgb = np.ascontiguousarray(self._rgb[::-1])  # OpenGL's rows run bottom-up
        d_64 = self._depth[::-1].astype(np.float64)
        depth = (self._d_coef / (d_64 + self._c_coef)).astype(np.float32)
        return Frame(
            rgb, depth, segmentation, self.K.copy(), self.T_world_camera(data), float(data.time)
        )

    def segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """Object id per pixel (H, W) of the current state, 0 = no object; one pass."""
        with _gl_released():
            self._update(data)
            return self._render_ids(with_depth=False)

    def _update(self, data: mujoco.MjData) -> None:
        if self._gl is not None:
            self._gl.make_current()
        mujoco.mjv_updateScene(
            self._model, data, self._option, None, self._camera,
            mujoco.mjtCatBit.mjCAT_ALL.value, self._scene,
        )  # fmt: skip

    def _render_ids(self, with_depth: bool) -> np.ndarray:
        """The segmentation pass (and its depth buffer into `_depth`): object id per pixel."""
        flags = self._scene.flags
        segment = [int(mujoco.mjtRndFlag.mjRND_SEGMENT), int(mujoco.mjtRndFlag.mjRND_IDCOLOR)]
        before = flags[segment].copy()
        flags[segment] = True
        try:
            mujoco.mjr_render(self._rect, self._scene, self._mjr)
        finally:
            flags[segment] = before
        mujoco.mjr_readPixels(self._ids, self._depth if with_depth else None, self._rect, self._mjr)
        # A pixel's colour is its geom's segid + 1 (0: background), in little-endian RGB.
        ids = self._ids[::-1].astype(np.int32)
        segid = ids[..., 0] | (ids[..., 1] << 8) | (ids[..., 2] << 16)
        ngeom = self._scene.ngeom
        segid_to_object = np.zeros(ngeom + 1, np.int32)
        for g in self._scene.geoms[:ngeom]:
            if g.segid != -1 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                segid_to_object[g.segid + 1] = self._geom_to_object[g.objid]
        return segid_to_object[segid]

    def close(self) -> None:
        """Release the GL context (from any thread); a closed camera renders no more."""
        with _gl_released():
            gl, mjr = self._gl, self._mjr
            self._gl = self._mjr = None
            if mjr is not None:
                if gl is not None:
                    gl.make_current()
                mjr.free()
            if gl is not None:
                gl.free()

    def __del__(self) -> None:
        # At interpreter exit EGL may already be torn down; there is nothing left to free.
        with contextlib.suppress(Exception):
            self.close()
