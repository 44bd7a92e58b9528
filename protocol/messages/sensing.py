"""Sensing messages: what the simulator (or a hardware bridge) observes."""

from __future__ import annotations

import numpy as np

from protocol.codec import array, message, struct


@struct
class CameraInfo:
    """Pinhole camera model, OpenCV convention (x right, y down, z forward).

    Attributes:
        K: 3x3 intrinsic matrix [px].
        T_world_camera: 4x4 pose of the camera optical frame in the world frame [m].
        width_px: image width [px].
        height_px: image height [px].
    """

    K: np.ndarray = array("<f8", (3, 3))
    T_world_camera: np.ndarray = array("<f8", (4, 4))
    width_px: int
    height_px: int


@message("torc.ObserveRequest")
class ObserveRequest:
    """Ask the sensing service for one synchronized RGB-D frame and joint state."""


@message("torc.Observation")
class Observation:
    """One RGB-D frame with instance segmentation and the robot's joint state.

    Attributes:
        stamp_s: capture time [s] on the simulator (or robot) clock.
        rgb: HxWx3 colour image, uint8.
        depth_m: HxW depth along the optical axis [m], float32. No return reads as 0
            (a real sensor's dropout; the simulator's depth noise model) or as a value past
            the scene (the simulator's background, beyond 10 m): readers treat both as none.
        segmentation: HxW int32 instance ids; 0 = not an object. In simulation these
            are the scene's object ids (ground truth); on hardware, a segmentation backend's.
        camera: intrinsics and pose.
        arm_q_rad: the 7 arm joint positions [rad].
        gripper_width_m: distance between the finger pads [m].
    """

    stamp_s: float
    rgb: np.ndarray = array("|u1", (None, None, 3))
    depth_m: np.ndarray = array("<f4", (None, None))
    segmentation: np.ndarray = array("<i4", (None, None))
    camera: CameraInfo
    arm_q_rad: np.ndarray = array("<f8", (7,))
    gripper_width_m: float
