"""Time per 640x480 frame: the sim camera's two passes against mujoco.Renderer's three.

For each scene, settles it at the observe pose, then renders `--frames` frames with
`services.sim.camera.Camera` (colour pass, then one segmentation pass whose depth buffer
is the depth image) and with `mujoco.Renderer` as the camera used it before (colour,
depth and segmentation passes), alternating `--rounds` times, and prints the mean ms per
frame of each and whether the RGB, depth and object ids agree bit for bit.

With `--shadow-sizes`, it then times the camera with the key light's shadow map at each
size (`world.SHADOW_MAP_PX` is the simulator's) and counts the RGB pixels that differ from
the frame at the first size (depth and ids never depend on it).

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.render_speed [--scenes demo clutter_0000]
[--shadow-sizes 4096 2048 1024]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import mujoco
import numpy as np

from benchmarks.settled import settled_at_observe
from services.robot.model import load_robot
from services.sim.camera import Camera
from services.sim.simulator import Simulator
from services.sim.world import CAMERA_NAME, HIDDEN_GROUP, object_body_name


class ThreePasses:
    """mujoco.Renderer's colour, depth and segmentation passes, ids mapped to objects."""

    def __init__(self, model: mujoco.MjModel, object_ids: list[int], width: int, height: int):
        self.renderer = mujoco.Renderer(model, height=height, width=width)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[HIDDEN_GROUP] = 0
        self.geom_object = np.zeros(model.ngeom, np.int32)
        for oid in object_ids:
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, object_body_name(oid))
            self.geom_object[model.geom_bodyid == body] = oid

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = self.renderer
        r.update_scene(data, camera=CAMERA_NAME, scene_option=self.option)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.enable_segmentation_rendering()
        seg = r.render()
        r.disable_segmentation_rendering()
        is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        ids = np.where(is_geom, self.geom_object[np.where(is_geom, seg[..., 0], 0)], 0)
        return rgb, depth, ids


def _ms_per_frame(camera: Camera, data: mujoco.MjData, frames: int) -> float:
    t0 = time.perf_counter()
    for _ in range(frames):
        camera.render(data)
    return (time.perf_counter() - t0) / frames * 1e3


def shadow_sizes(sim: Simulator, ids: list[int], sizes: list[int], frames: int, rounds: int):
    """Print ms per frame at each shadow map size and the RGB pixels that differ from the
    first size's frame; the model's own size is restored."""
    quality, own = sim.model.vis.quality, sim.model.vis.quality.shadowsize
    cameras: dict[int, Camera] = {}
    try:
        for size in sizes:  # the map's size is read when the render context is made
            quality.shadowsize = size
            cameras[size] = Camera(sim.model, ids)
    finally:
        quality.shadowsize = own
    reference = cameras[sizes[0]].render(sim.data).rgb.astype(np.int16)
    times: dict[int, list[float]] = {size: [] for size in sizes}
    for _ in range(rounds):
        for size in sizes:
            times[size].append(_ms_per_frame(cameras[size], sim.data, frames))
    first = statistics.median(times[sizes[0]])
    for size in sizes:
        rgb = cameras[size].render(sim.data).rgb.astype(np.int16)
        diff = np.abs(rgb - reference).max(axis=2)
        ms = statistics.median(times[size])
        print(
            f"  shadow map {size}: {ms:.1f} ms per frame ({first / ms:.2f}x the {sizes[0]}'s); "
            f"RGB pixels differing from it {int((diff > 0).sum())} of {diff.size} "
            f"({int((diff > 8).sum())} by more than 8 levels)"
        )
        cameras[size].close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["demo", "clutter_0000"])
    parser.add_argument("--frames", type=int, default=10, help="frames per timing (10)")
    parser.add_argument("--rounds", type=int, default=3, help="alternations (3)")
    parser.add_argument(
        "--shadow-sizes", type=int, nargs="*", default=[], metavar="PX",
        help="also time the camera at these shadow map sizes, pixels against the first's",
    )  # fmt: skip
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    robot = load_robot()
    print(f"load at start: {os.getloadavg()[0]:.2f}")
    for name in args.scenes:
        sim = settled_at_observe(name, robot)
        ids = [o.id for o in sim.scene.objects]
        camera, reference = Camera(sim.model, ids), ThreePasses(sim.model, ids, 640, 480)
        frame, (rgb, depth, seg) = camera.render(sim.data), reference.render(sim.data)
        same = (
            np.array_equal(frame.rgb, rgb)
            and np.array_equal(frame.depth_m, depth)
            and np.array_equal(frame.segmentation, seg)
        )
        times: dict[str, list[float]] = {"two passes": [], "three passes": []}
        for _ in range(args.rounds):
            for label, renderer in (("two passes", camera), ("three passes", reference)):
                t0 = time.perf_counter()
                for _ in range(args.frames):
                    renderer.render(sim.data)
                times[label].append((time.perf_counter() - t0) / args.frames * 1e3)
        two, three = (statistics.median(times[k]) for k in ("two passes", "three passes"))
        print(
            f"{name}: two passes {two:.1f} ms, three passes {three:.1f} ms per frame "
            f"({three / two:.2f}x); pixels the same: {same}"
        )
        camera.close()
        reference.renderer.close()
        if args.shadow_sizes:
            shadow_sizes(sim, ids, args.shadow_sizes, args.frames, args.rounds)
        sim.close()
    print(f"load at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
