"""How well a segmentation backend finds the objects, against the simulator's truth.

For each dataset scene at its start state (the sim service's first observation), the
classical backend (`services.perception.segment_classical`) labels the RGB-D frame twice:
with the table height the episode info gives, and with the table plane fitted. Its
segments are matched to the ground-truth objects (the observation's segmentation: ids > 0
are objects, 0 is table, bin, robot and background; objects with fewer than
`SEEN_MIN_PIXELS` pixels count as not seen and are left out) by the Hungarian method on
IoU; a pair with IoU >= `MATCH_IOU` is a match. Printed per mode: mean IoU of the matches,
mean IoU over all seen objects (0 for a missed one), over-segmentations (an object of
which two or more segments each hold >= `PIECE` of its pixels), under-segmentations (a
segment holding >= `PIECE` of each of two or more objects), objects and segments left
unmatched, stray pixels (pixels of a matched segment that show another object: a grasp
or a lift planned on such a segment meets that object's surface) and the time per frame
(median, p90). A bench-side check only: no policy sees
the truth.

``--backend remote`` scores the GPU server's segmenter instead (Grounding DINO + SAM 2,
`services.segmenter`), asked over the bus as perception asks it, with each scene's target
description: one mode, its time per frame the round trip perception waits for; it also
counts the frames whose target label is the true target's segment. The segmenter is the
one at ``--connect ROUTER --ns NS`` (e.g. on the GPU server), or else one this script
starts with the flags after ``--`` (``--weights DIR``, ``--device cuda``; see
``python -m services.segmenter --help``). It runs in its own process: torch must not share
one with MuJoCo's EGL renderer.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.segmentation_accuracy [--limit N]``;
``... --backend remote -- --weights ~/weights --device cuda``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.router import Router
from services.common.visibility import SEEN_MIN_PIXELS
from services.launch import flags
from services.launch.demo import free_port
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.supervisor import Supervisor, sigterm_exits
from services.perception.segment_classical import segment
from services.sim.service import SimConfig, SimService

SCENES = Path(__file__).resolve().parents[1] / "data" / "scenes"
MATCH_IOU = 0.5  # a segment and an object with at least this IoU are the same instance
PIECE = 0.2  # a share of an object's pixels that makes a segment a piece of it
REMOTE_TIMEOUT_S = 120.0  # one frame through the segmenter (a CPU model takes seconds) [s]


def overlaps(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel counts shared by every (object, segment) pair, and each one's size.

    Returns:
        (inter, object_px, segment_px): inter[i, j] pixels of object i in segment j, the
        objects and segments in increasing id order.
    """
    objects, truth_idx = np.unique(truth, return_inverse=True)
    segments, pred_idx = np.unique(pred, return_inverse=True)
    inter = np.zeros((len(objects), len(segments)), np.int64)
    np.add.at(inter, (truth_idx.ravel(), pred_idx.ravel()), 1)
    obj_px, seg_px = inter.sum(axis=1), inter.sum(axis=0)
    keep_o, keep_s = objects > 0, segments > 0  # drop the background row and column
    return inter[keep_o][:, keep_s], obj_px[keep_o], seg_px[keep_s]


@dataclass
class Tally:
    """Pooled counts of one mode over the scenes."""

    matched_iou: list[float] = field(default_factory=list)
    all_iou: list[float] = field(default_factory=list)
    over: int = 0
    under: int = 0
    missed: int = 0
    spurious: int = 0
    objects: int = 0
    segments: int = 0
    stray_px: int = 0
    matched_px: int = 0
    times_s: list[float] = field(default_factory=list)

    def add(self, pred: np.ndarray, truth: np.ndarray) -> str:
        """Score one frame; return its line of counts."""
        inter, obj_px, seg_px = overlaps(pred, truth)
        on_objects = inter.sum(axis=0)  # each segment's pixels on any object, seen or not
        seen = obj_px >= SEEN_MIN_PIXELS
        inter, obj_px = inter[seen], obj_px[seen]
        iou = inter / (obj_px[:, None] + seg_px[None, :] - inter)
        rows, cols = linear_sum_assignment(-iou) if iou.size else ([], [])
        good = [(r, c) for r, c in zip(rows, cols, strict=True) if iou[r, c] >= MATCH_IOU]
        best = np.zeros(len(obj_px))
        for r, c in good:
            best[r] = iou[r, c]
        pieces = inter >= PIECE * obj_px[:, None]
        over = int((pieces.sum(axis=1) >= 2).sum())
        under = int((pieces.sum(axis=0) >= 2).sum())
        for r, c in good:
            self.matched_px += int(seg_px[c])
            self.stray_px += int(on_objects[c] - inter[r, c])
        self.matched_iou += [float(iou[r, c]) for r, c in good]
        self.all_iou += best.tolist()
        self.over, self.under = self.over + over, self.under + under
        self.missed += len(obj_px) - len(good)
        self.spurious += len(seg_px) - len(good)
        self.objects, self.segments = self.objects + len(obj_px), self.segments + len(seg_px)
        return f"{len(obj_px)}/{len(seg_px)}/{len(good)} {best.mean():.2f} {over}/{under}"

    def summary(self) -> str:
        t = np.asarray(self.times_s) * 1000
        return (
            f"{self.objects} objects, {self.segments} segments; "
            f"mean IoU matched {np.mean(self.matched_iou):.3f} ({len(self.matched_iou)}), "
            f"all objects {np.mean(self.all_iou):.3f}; over-seg {self.over}, "
            f"under-seg {self.under}; unmatched objects {self.missed}, "
            f"segments {self.spurious}; stray pixels {self.stray_px} "
            f"({100 * self.stray_px / max(self.matched_px, 1):.2f}% of matched segments'); "
            f"time/frame median {np.median(t):.0f} ms, "
            f"p90 {np.percentile(t, 90):.0f} ms"
        )


def main(argv: list[str] | None = None) -> None:
    sigterm_exits()  # a SIGTERM still stops the segmenter this script may start
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=None, help="only the first N scenes")
    parser.add_argument("--scenes", type=Path, default=SCENES, help="folder of clutter_*.json")
    parser.add_argument(
        "--backend", choices=("classical", "remote"), default="classical",
        help="classical (default), or the GPU server's segmenter over the bus",
    )  # fmt: skip
    parser.add_argument(
        "--connect", type=flags.endpoint, help="remote: the router of a running segmenter"
    )
    parser.add_argument("--ns", default="segbench", help="remote: its namespace (segbench)")
    parser.add_argument(
        "segmenter_args", nargs="*", metavar="-- SEGMENTER FLAGS",
        help="remote without --connect: flags of the segmenter this script starts",
    )  # fmt: skip
    args = parser.parse_args(argv)
    paths = sorted(args.scenes.glob("clutter_*.json"))[: args.limit]
    if not paths:
        raise SystemExit(f"no clutter_*.json scenes in {args.scenes}")
    print(f"load average {os.getloadavg()[0]:.2f}; {len(paths)} scenes")
    if args.backend == "remote":
        with _segmenter(args) as ask:
            _score_remote(paths, ask)
    else:
        _score_classical(paths)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


def _first_frame(path: Path) -> tuple[m.Observation, m.EpisodeInfo]:
    """The scene's start state as the simulator renders it, and its episode info."""
    sim = SimService(SimConfig(scene=str(path)))
    try:
        return sim.observe(m.ObserveRequest()), sim.episode_info(m.EpisodeInfoRequest())
    finally:
        sim.close()


def _score_classical(paths: list[Path]) -> None:
    print("scene  known table: objects/segments/matched meanIoU over/under  |  fitted plane")
    modes = {"known table height": Tally(), "fitted table plane": Tally()}
    for path in paths:
        obs, info = _first_frame(path)
        line = [path.stem]
        for tally, z in zip(modes.values(), (info.table_z_m, None), strict=True):
            t0 = time.perf_counter()
            labels = segment(obs.rgb, obs.depth_m, obs.camera.K, obs.camera.T_world_camera, z)
            tally.times_s.append(time.perf_counter() - t0)
            line.append(tally.add(labels, obs.segmentation))
        print("  ".join(line[:2]) + "  |  " + line[2])
    for name, tally in modes.items():
        print(f"{name}: {tally.summary()}")


Ask = Callable[[m.SegmentRequest], m.SegmentReply]


@contextlib.contextmanager
def _segmenter(args: argparse.Namespace) -> Iterator[Ask]:
    """A call of the segmenter at ``--connect``, or of one started here (its own process)."""
    with contextlib.ExitStack() as stack:
        endpoint = args.connect
        if endpoint is None:
            router = stack.enter_context(Router(free_port()))
            spec = ServiceSpec(K.SEGMENTER, "services.segmenter", args=tuple(args.segmenter_args))
            logs = Path(tempfile.mkdtemp(prefix="torc-segbench-"))
            manifest = Manifest(services=(spec,), name="segbench")
            sup = stack.enter_context(Supervisor(manifest, router.endpoint, args.ns, logs))
            sup.wait_ready(300.0)
            endpoint = router.endpoint
        bus = stack.enter_context(Bus.connect(endpoint, "segbench"))
        keys = K.Keys(args.ns)
        health = bus.call(keys.endpoint(K.SEGMENTER, K.HEALTH), m.HealthRequest(),
                          m.HealthReply, 30.0)  # fmt: skip
        print(f"segmenter: {health.detail.get('model', '?')}")
        key = keys.endpoint(K.SEGMENTER, K.SEGMENT)
        yield lambda request: bus.call(key, request, m.SegmentReply, REMOTE_TIMEOUT_S)


def _score_remote(paths: list[Path], ask: Ask) -> None:
    print("scene  remote: objects/segments/matched meanIoU over/under  target")
    tally, target_right = Tally(), 0
    for path in paths:
        obs, info = _first_frame(path)
        request = m.SegmentRequest(rgb=obs.rgb, target_description=info.target_description)
        t0 = time.perf_counter()
        reply = ask(request)
        tally.times_s.append(time.perf_counter() - t0)
        line = tally.add(reply.labels, obs.segmentation)
        truth = obs.segmentation[reply.labels == reply.target_label] if reply.target_label else []
        right = len(truth) > 0 and np.bincount(truth).argmax() == info.target_id
        target_right += bool(right)
        print(f"{path.stem}  {line}  {'right' if right else 'wrong or none'}")
    print(f"remote segmenter: {tally.summary()}; target label on the true target in "
          f"{target_right} of {len(paths)} frames")  # fmt: skip


if __name__ == "__main__":
    main()
